"""The servo platen (docs/model.md §7) reaches and holds its target stress."""

import pytest

import engine
from conftest import paper_material


@pytest.mark.parametrize("target", [4e5, 1.2e6])
def test_servo_reaches_and_holds_target_within_1_percent(packing_400, target):
    p, mat = packing_400
    s = engine.Scene(p.x, p.y, p.r, box=p.box)
    servo = engine.Servo(sigma_v=target)
    # Given a packing at 0.2 MPa, When the servo is asked for a new stress
    assert abs(engine.sigma_v(s, mat) - target) >= 0.49 * target
    # Then it gets within 1 % in under 5,000 steps (past the transient of the
    # specimen's own rearrangement) ...
    engine.advance(s, mat, 5000, servo=servo)
    # ... and holds it within 1 % at every check for the next 20,000 steps
    worst = 0.0
    for _ in range(200):
        engine.advance(s, mat, 100, servo=servo)
        worst = max(worst, abs(engine.sigma_v(s, mat) - target) / target)
    assert worst < 0.01
    # and σv really is the top wall force over the width (1 m thick)
    top = engine.wall_forces(s, mat)[3]
    assert engine.sigma_v(s, mat) == pytest.approx(top / s.width)


def test_servo_speed_is_capped_and_gain_validated():
    with pytest.raises(ValueError, match="gain"):
        engine.Servo(1e5, gain=1.5)
    with pytest.raises(ValueError, match="sigma_v"):
        engine.Servo(float("nan"))
    # an empty box: the platen moves down at exactly its maximum speed
    mat = paper_material()
    s = engine.Scene([0.05], [0.01], [2e-3], box=(0.0, 0.1, 0.0, 0.1))
    dt = engine.safe_dt(s, mat)
    engine.advance(s, mat, 100, dt=dt, servo=engine.Servo(1e5, max_speed=0.01))
    assert s.box[3] == pytest.approx(0.1 - 100 * dt * 0.01, rel=1e-9)


def test_servo_needs_a_box():
    s = engine.Scene([0.0], [0.0], [1e-3])
    with pytest.raises(ValueError, match="box"):
        engine.advance(s, paper_material(), 10, servo=engine.Servo(1e5))

"""The per-particle quantities of the exports (force sum, contact torque, Love–Weber
stress, size classes, walls) on hand-built contacts whose values are worked out by hand
in the comments, independently of the code."""

import numpy as np

from engine.viz.exports import quantities

PI = np.pi


def three_disks():
    # disk 0 at the origin (r = 1) on the bottom wall; disk 1 at (1.5, 0) (r = 0.8)
    # pressed against it; disk 2 (r = 0.5) far away, touching nothing
    return {"x": np.array([0.0, 1.5, 10.0]), "y": np.array([0.0, 0.0, 10.0]),
            "r": np.array([1.0, 0.8, 0.5]),
            "contacts": {"i": np.array([0]), "j": np.array([1]), "fn": np.array([3.0]),
                         "ft": np.array([1.0])},
            "wall_contacts": {"p": np.array([0]), "wall": np.array([2]),
                              "fn": np.array([2.0]), "ft": np.array([0.5])}}


def test_force_torque_and_stress_by_hand():
    out = quantities.particle_loads(three_disks())
    # n = (1, 0) from 0 to 1, t = (0, 1): the force on 1 is 3 n + 1 t = (3, 1), on 0
    # (-3, -1); the bottom wall (n = (0, 1), t = (-1, 0)) pushes 0 with (-0.5, 2)
    np.testing.assert_allclose(out["force"], [[-3.5, 1.0], [3.0, 1.0], [0.0, 0.0]])
    # torques l × f: on 0, (1, 0) × (-3, -1) = -1 and (0, -1) × (-0.5, 2) = -0.5;
    # on 1, (-0.8, 0) × (3, 1) = -0.8
    np.testing.assert_allclose(out["torque"], [-1.5, -0.8, 0.0])
    # σ_0 = -(1/π) sym[(-3,-1)⊗(1,0) + (-0.5,2)⊗(0,-1)] = -(1/π) sym[[-3, .5], [-1, -2]]
    #     = [[3, 0.25], [0.25, 2]] / π
    # σ_1 = -(1/(0.64π)) sym[(3,1)⊗(-0.8,0)] = [[2.4, 0.4], [0.4, 0]] / (0.64π)
    np.testing.assert_allclose(out["stress"], [[3 / PI, 2 / PI, 0.25 / PI],
                                               [3.75 / PI, 0.0, 0.625 / PI],
                                               [0.0, 0.0, 0.0]], rtol=1e-12, atol=1e-15)


def test_stored_normals_are_used():
    fr = three_disks()
    # a stored normal overrides the centres (a named state stores the kernel's normals)
    fr["contacts"].update(nx=np.array([0.0]), ny=np.array([1.0]))
    out = quantities.particle_loads(fr)
    # force on 1: 3 (0, 1) + 1 (-1, 0) = (-1, 3)
    np.testing.assert_allclose(out["force"][1], [-1.0, 3.0])


def test_size_types_by_class_and_octave():
    classes = quantities.size_classes(np.array([3e-3, 5e-3, 4e-3, 5e-3, 3e-3]))
    assert classes.tolist() == [5e-3, 4e-3, 3e-3]
    r = np.array([5e-3, 3e-3, 4e-3, 2e-3, 1e-3, 0.7e-3, 3.5e-3])
    # intact grains 1..3; fragments: 2 mm, 3.5 mm (> r_min / 2) -> 4; 1 mm (3/1 = 2^1.58)
    # -> 5; 0.7 mm (3/0.7 = 2^2.1) -> 6
    assert quantities.size_type(r, classes).tolist() == [1, 3, 2, 4, 5, 6, 4]


def test_walls_and_field_data_of_a_state():
    box = (0.0, 0.03, 0.0, 0.04)
    seg = quantities.walls(box)
    assert seg.tolist() == [[[0, 0], [0, 0.04]], [[0.03, 0], [0.03, 0.04]],
                            [[0, 0], [0.03, 0]], [[0, 0.04], [0.03, 0.04]]]
    # a named state: σv from its top wall (wall 3): (600 + 300) N / 0.03 m = 0.03 MPa;
    # e = (0.03·0.04 − 2π·0.01²)/(2π·0.01²) from its two disks
    fr = {"box": box, "r": np.array([0.01, 0.01]), "steps": 7, "t": 0.5,
          "wall_contacts": {"p": np.array([0, 1, 1]), "wall": np.array([3, 3, 2]),
                            "fn": np.array([600.0, 300.0, 50.0]), "ft": np.zeros(3)}}
    fd = quantities.field_data(fr)
    assert abs(fd["sigma_v_mpa"] - 0.03) < 1e-15
    solid = 2 * PI * 1e-4
    assert abs(fd["e"] - (0.03 * 0.04 - solid) / solid) < 1e-12
    assert (fd["steps"], fd["round"], fd["t"], fd["n_particles"]) == (7, -1, 0.5, 2)

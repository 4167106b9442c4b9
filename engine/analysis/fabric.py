"""Contact fabric and force polar analysis, eqs (5)–(6) (docs/model.md §1, §5).

Conventions: n = (nx, ny) unit contact normal, θ = atan2(ny, nx) folded to [0, π)
(θ = 90° is a vertical contact); t = n rotated +90°; the force on the second body is
fn·n + ft·t with fn ≥ 0 [N] and ft signed [N]. Both are invariant under i↔j.
"""

import numpy as np

__all__ = [
    "contact_angles",
    "polar_histogram",
    "fit_normal_ellipse",
    "fit_tangential_rose",
    "fit_abs_tangential_rose",
    "fabric_fits",
]


def contact_angles(nx, ny):
    """Contact angle θ = atan2(ny, nx) mod π [rad], in [0, π) (docs/model.md §1).

    A normal and its opposite give the same θ."""
    th = np.mod(np.arctan2(np.asarray(ny, float), np.asarray(nx, float)), np.pi)
    # np.mod can round tiny negative angles up to exactly π, and may return −0.0
    return np.where(th >= np.pi, 0.0, th) + 0.0


def polar_histogram(nx, ny, fn, ft, bin_deg=10.0):
    """Angular histogram of contacts with fn > 0 over [0°, 180°) (docs/model.md §5).

    Returns a dict of arrays, one entry per bin:
      "theta_deg" bin centres [deg] (5, 15, …, 175 for 10° bins),
      "count"     contacts per bin [-] (int),
      "density"   f(θ_k) = N_k/(N_total·Δθ) [1/rad] (∫₀^π f dθ = 1; uniform = 1/π),
      "mean_fn"   mean normal force F̄n(θ_k) [N], NaN for empty bins (eq. 5 data),
      "mean_ft"   mean SIGNED tangential force F̄t(θ_k) [N], NaN for empty bins (eq. 6 data),
      "mean_abs_ft" mean |Ft| per bin [N], NaN for empty bins (wetdem's reading of the paper's rose plots).
    bin_deg must divide 180."""
    nbins = int(round(180.0 / bin_deg))
    if nbins < 1 or abs(nbins * bin_deg - 180.0) > 1e-9 * 180.0:
        raise ValueError(f"bin_deg={bin_deg} must divide 180")
    fn = np.asarray(fn, float)
    ft = np.asarray(ft, float)
    keep = fn > 0.0
    th = contact_angles(np.asarray(nx, float)[keep], np.asarray(ny, float)[keep])
    fn, ft = fn[keep], ft[keep]
    dth = np.pi / nbins
    k = np.clip(np.floor(th / dth).astype(np.int64), 0, nbins - 1)
    count = np.bincount(k, minlength=nbins)
    sum_fn = np.bincount(k, weights=fn, minlength=nbins)
    sum_ft = np.bincount(k, weights=ft, minlength=nbins)
    sum_aft = np.bincount(k, weights=np.abs(ft), minlength=nbins)
    ntot = int(count.sum())
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_fn = np.where(count > 0, sum_fn / count, np.nan)
        mean_ft = np.where(count > 0, sum_ft / count, np.nan)
        mean_abs_ft = np.where(count > 0, sum_aft / count, np.nan)
    density = count / (ntot * dth) if ntot > 0 else np.zeros(nbins)
    return {
        "theta_deg": (np.arange(nbins) + 0.5) * (180.0 / nbins),
        "count": count.astype(np.int64),
        "density": density,
        "mean_fn": mean_fn,
        "mean_ft": mean_ft,
        "mean_abs_ft": mean_abs_ft,
    }


def _valid(theta, values, weights):
    theta = np.asarray(theta, float).ravel()
    values = np.asarray(values, float).ravel()
    w = np.ones_like(values) if weights is None else np.asarray(weights, float).ravel()
    ok = np.isfinite(values) & np.isfinite(theta) & np.isfinite(w) & (w > 0)
    return theta[ok], values[ok], w[ok]


def fit_normal_ellipse(theta_rad, mean_fn, weights=None):
    """Fit eq. (5) F̄n² = a² cos²θ + b² sin²θ; returns (a, b) [N].

    Weighted linear least squares on F̄n² in the unknowns (a², b²); NaN bins (and
    weights ≤ 0) are ignored. a = F̄n(0°) (horizontal contacts), b = F̄n(90°)
    (vertical contacts). A negative fitted a² or b² gives NaN for that value."""
    th, f, w = _valid(theta_rad, mean_fn, weights)
    if th.size < 2:
        return float("nan"), float("nan")
    sw = np.sqrt(w)
    m = np.column_stack([np.cos(th) ** 2, np.sin(th) ** 2]) * sw[:, None]
    sol, *_ = np.linalg.lstsq(m, f**2 * sw, rcond=None)
    with np.errstate(invalid="ignore"):
        a, b = np.sqrt(sol)
    return float(a), float(b)


def fit_tangential_rose(theta_rad, mean_ft, weights=None):
    """Fit eq. (6) F̄t = c sin 2θ; returns c [N].

    c = Σ w F̄t sin2θ / Σ w sin²2θ (weighted least squares), NaN bins ignored."""
    th, f, w = _valid(theta_rad, mean_ft, weights)
    s = np.sin(2.0 * th)
    den = float(np.sum(w * s * s))
    return float(np.sum(w * f * s) / den) if den > 0 else float("nan")


def fit_abs_tangential_rose(theta_rad, mean_abs_ft, weights=None):
    """Fit the magnitude form of eq. (6), mean |Ft|(θ) = |c sin 2θ|; returns c ≥ 0 [N].

    wetdem reads the paper's tangential roses as plots of |Ft| (the paper does not say
    whether Ft is signed) and compares their c with this one: per-bin means of |Ft|
    fitted by weighted least squares, c = Σ w |F̄t| |sin2θ| / Σ w sin²2θ. Unlike the
    signed fit it does not vanish when shear forces of both signs share a bin."""
    th, f, w = _valid(theta_rad, mean_abs_ft, weights)
    s = np.abs(np.sin(2.0 * th))
    den = float(np.sum(w * s * s))
    return float(np.sum(w * np.abs(f) * s) / den) if den > 0 else float("nan")


def fabric_fits(nx, ny, fn, ft, bin_deg=10.0):
    """a, b, c [N] of eqs (5)–(6) from contact arrays (docs/model.md §5), and c_abs [N],
    the fit of per-bin mean |Ft| to |c sin 2θ| (fit_abs_tangential_rose).

    The contacts are binned with polar_histogram (fn > 0 only) and the fits are done on
    the bin means at the bin centres, each bin weighted by its contact count N_k (so a
    bin counts in proportion to the contacts it holds; empty bins drop out). Evaluating
    the fit at bin centres attenuates the anisotropy by the factor sin(Δθ)/Δθ
    (≈ 0.995 for 10° bins), i.e. a bias of a few 0.1 % on a, b, c."""
    h = polar_histogram(nx, ny, fn, ft, bin_deg)
    th = np.deg2rad(h["theta_deg"])
    w = h["count"].astype(float)
    a, b = fit_normal_ellipse(th, h["mean_fn"], w)
    c = fit_tangential_rose(th, h["mean_ft"], w)
    c_abs = fit_abs_tangential_rose(th, h["mean_abs_ft"], w)
    return {"a": a, "b": b, "c": c, "c_abs": c_abs}

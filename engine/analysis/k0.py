"""Earth pressure coefficient at rest from the force polar fits, eqs (9)–(10) (docs/model.md §5)."""

import numpy as np

__all__ = ["k0_eq10", "k0_eq10_abs", "k0_eq9_quadrature"]

# c_k = (2k)! / (4^k (k!)^2 (2k+1)): arcsin(z)/z = Σ c_k z^(2k), arcsinh(z)/z = Σ c_k (−z²)^k
_C = np.array([1.0, 1 / 6, 3 / 40, 5 / 112, 35 / 1152, 63 / 2816, 231 / 13312, 143 / 10240])
_SERIES_LIMIT = 1e-3  # |v| below which the series is used (truncation error < 1e-25)


def _s(v):
    """S(v) = arcsinh(√v)/√v for v > 0, arcsin(√−v)/√−v for v < 0, S(0) = 1 (analytic in v)."""
    v = np.asarray(v, float)
    out = np.empty_like(v)
    small = np.abs(v) < _SERIES_LIMIT
    vs = v[small]
    out[small] = np.polyval((_C * (-1.0) ** np.arange(_C.size))[::-1], vs)
    pos = (~small) & (v > 0)
    neg = (~small) & (v < 0)
    zp = np.sqrt(v[pos])
    out[pos] = np.arcsinh(zp) / zp
    zn = np.sqrt(-v[neg])
    out[neg] = np.arcsin(np.minimum(zn, 1.0)) / zn
    return out


def k0_eq10(a, b, c):
    """K0 [-] from the closed form eq. (10), x = b/a, y = c/a (a, b, c in [N], a, b > 0).

    num = x + arcsinh(√(x²−1))/√(x²−1) − 4y/3, den = 1 + x²·arcsin(√(x²−1)/x)/√(x²−1) + 4y/3
    for x > 1 (arccsc(x/√(x²−1)) = arcsin(√(x²−1)/x)); for x < 1 the analytic continuation
    num = x + arcsin(√(1−x²))/√(1−x²) − 4y/3, den = 1 + x²·arcsinh(√(1−x²)/x)/√(1−x²) + 4y/3;
    x = 1 gives (3−2y)/(3+2y) (docs/model.md §5). Both are written as num = x + S(x²−1),
    den = 1 + x·S(−(x²−1)/x²) with S evaluated by its power series near 0, so x → 1 is
    smooth. Accepts scalars or broadcastable arrays."""
    a, b, c = (np.asarray(v, float) for v in (a, b, c))
    x = b / a
    y = c / a
    u = x * x - 1.0
    num = x + _s(u) - 4.0 * y / 3.0
    den = 1.0 + x * _s(-u / (x * x)) + 4.0 * y / 3.0
    k = num / den
    return float(k) if k.ndim == 0 else k


def k0_eq10_abs(a, b, c_abs):
    """K0 [-] by eq. (10) with the |Ft|-based c (fabric.fit_abs_tangential_rose).

    The magnitude fit loses the sign of c; it is taken positive, the sign of K0 loading
    under a vertical major stress (docs/model.md §5), which lowers K0 (the −4y/3, +4y/3
    terms). wetdem reads the paper's c = 0.96 kN as such a magnitude (the paper does not say)."""
    return k0_eq10(a, b, np.abs(np.asarray(c_abs, float)))


def _simpson(fx, h):
    return h / 3.0 * (fx[0] + fx[-1] + 4.0 * fx[1:-1:2].sum() + 2.0 * fx[2:-1:2].sum())


def k0_eq9_quadrature(a, b, c, density=None, n=20001):
    """K0 [-] by numerical integration of eq. (9) (composite Simpson, n points per range).

    F̄n(θ) = √(a² cos²θ + b² sin²θ) (eq. 5), F̄t(θ) = c sin 2θ (eq. 6), a, b, c [N].
    Numerator ∫_{−π/2}^{π/2} [F̄n cosθ − F̄t sinθ] f dθ, denominator
    ∫_0^π [F̄n sinθ + F̄t cosθ] f dθ. density: callable f(θ) [1/rad] defined on [0, π),
    evaluated at θ mod π (f is π-periodic); default uniform 1/π (then eq. 9 = eq. 10)."""
    n = int(n) + (1 - int(n) % 2)  # Simpson needs an odd number of points
    fdens = (lambda t: np.full_like(t, 1.0 / np.pi)) if density is None else density

    def fbar(t):
        return np.sqrt((a * np.cos(t)) ** 2 + (b * np.sin(t)) ** 2), c * np.sin(2.0 * t)

    t1 = np.linspace(-0.5 * np.pi, 0.5 * np.pi, n)
    fn1, ft1 = fbar(t1)
    num = _simpson((fn1 * np.cos(t1) - ft1 * np.sin(t1)) * fdens(np.mod(t1, np.pi)), t1[1] - t1[0])
    t2 = np.linspace(0.0, np.pi, n)
    fn2, ft2 = fbar(t2)
    den = _simpson((fn2 * np.sin(t2) + ft2 * np.cos(t2)) * fdens(np.mod(t2, np.pi)), t2[1] - t2[0])
    return float(num / den)

"""Fits the polynomial behind percept's portable natural log (src/rng.rs,
shaders/philox.wgsl): ln(1 + f) = f * g(f) for f in [sqrt(1/2) - 1, sqrt(2) - 1].

g is a Chebyshev interpolant converted to monomials; the coefficients are
printed as f32 literals. Run: python3 tools/fit_log_poly.py (needs numpy).
"""
import numpy as np

lo, hi = np.sqrt(0.5) - 1.0, np.sqrt(2.0) - 1.0
deg = 11
f = np.polynomial.chebyshev.chebpts1(200) * (hi - lo) / 2 + (hi + lo) / 2
g = np.log1p(f) / f
cheb = np.polynomial.Chebyshev.fit(f, g, deg, domain=[lo, hi])
mono = cheb.convert(kind=np.polynomial.Polynomial, domain=[-1, 1], window=[-1, 1]).coef
x = np.linspace(lo, hi, 100001)
x = x[np.abs(x) > 1e-12]
approx = x * np.polynomial.polynomial.polyval(x, mono)
# Horner in f32, as the shader does it.
c32 = mono.astype(np.float32)
acc = np.full_like(x, c32[-1], dtype=np.float32)
for c in c32[-2::-1]:
    acc = (acc * x.astype(np.float32)).astype(np.float32) + c
f32v = (x.astype(np.float32) * acc).astype(np.float32)
print("max abs err (f64 eval):", np.max(np.abs(approx - np.log1p(x))))
print("max abs err (f32 Horner):", np.max(np.abs(f32v.astype(np.float64) - np.log1p(x))))
print("coefficients of g, constant term first:")
for c in c32:
    print(f"    {float(c)!r},")

#!/usr/bin/env python3
"""High-precision reference values for sarex-core's `special` and `spatial` tests.

Writes `truncnorm_reference.csv` next to this script. Regenerate with

    pip install mpmath
    python3 core/testdata/truncnorm_reference.py

Every input is an IEEE-754 double (written with Python's shortest round-trip `repr`),
converted to mpmath exactly, and every function is evaluated with 60 significant digits,
so the stored outputs are the correctly rounded doubles of the exact values.

Rows (`kind,x1,x2,x3,value,ln_value`):

* `truncnorm,r,mu,sigma,G,lnG`: the normal density truncated to [0, inf),
  G = phi((r - mu)/sigma) / sigma / Phi(mu/sigma), i.e.
  scipy.stats.truncnorm.pdf(r, a=-mu/sigma, b=inf, loc=mu, scale=sigma).
  `value` is 0 when G is below the smallest normal double (compare `ln_value` then).
* `norm_sf,t,,,Q(t),ln Q(t)` with Q = 1 - Phi, the standard normal survival function.
* `norm_pdf,t,,,phi(t),ln phi(t)`.
* `erfcx,x,,,exp(x^2) erfc(x),ln of it`.
"""

import csv
import os
import sys

import mpmath as mp

mp.mp.dps = 60
SMALLEST_NORMAL = sys.float_info.min


def erfcx(x):
    """exp(x^2) erfc(x) for an mpf x."""
    if x > 10**6:
        # Asymptotic series 1/(x sqrt(pi)) * sum_k (-1)^k (2k-1)!! / (2x^2)^k; at x > 1e6
        # the terms fall by a factor < 1e-12 each, so a few terms give 60 digits.
        total, term, k = mp.mpf(0), mp.mpf(1), 0
        while abs(term) > mp.mpf(10) ** (-70):
            total += term
            k += 1
            term *= -(2 * k - 1) / (2 * x * x)
        return total / (x * mp.sqrt(mp.pi))
    return mp.exp(x * x) * mp.erfc(x)


def ln_norm_sf(t):
    """ln Q(t) = ln(erfc(t / sqrt 2) / 2), without forming Q when it would be tiny."""
    x = t / mp.sqrt(2)
    if x > 0:
        return -t * t / 2 + mp.log(erfcx(x) / 2)
    # Q(t) = 1 - Q(-t) with Q(-t) <= 1/2: log1p keeps a tiny ln Q(t) relatively exact.
    return mp.log1p(-mp.erfc(-x) / 2)


def ln_norm_pdf(t):
    return -t * t / 2 - mp.log(mp.sqrt(2 * mp.pi))


def as_double(v):
    """The double nearest to v; 0.0 if v is below the normal range."""
    f = float(v)
    return f if abs(f) >= SMALLEST_NORMAL or f == 0.0 else 0.0


def main():
    rows = []

    # Truncated Gaussian: mu/sigma from -40 to 40, r - mu from -30 to +30 sigma.
    ratios = [-40.0, -20.0, -10.0, -5.0, -2.0, -1.0, -0.5, -0.01, 0.0, 0.01, 0.5, 1.0,
              2.0, 5.0, 10.0, 20.0, 40.0]
    sigmas = [0.05, 0.3, 1.0, 2.5]
    offsets = [-30.0, -20.0, -10.0, -5.0, -2.0, -1.0, -0.25, 0.0, 0.25, 1.0, 2.0, 5.0,
               10.0, 20.0, 30.0]
    points = {}
    for ratio in ratios:
        for sigma in sigmas:
            mu = ratio * sigma
            # r - mu = k sigma, and r = k sigma just above the truncation point (for
            # mu << 0 that is where the density lives: (r - mu)/sigma >= -mu/sigma there).
            candidates = [mu + k * sigma for k in offsets] + [k * sigma for k in [0.0, 0.1, 1.0, 5.0]]
            for r in candidates:  # doubles; used exactly below
                if r >= 0.0:
                    points[(r, mu, sigma)] = None
    for r, mu, sigma in points:
        rm, mum, sm = mp.mpf(r), mp.mpf(mu), mp.mpf(sigma)
        ln_g = ln_norm_pdf((rm - mum) / sm) - mp.log(sm) - ln_norm_sf(-mum / sm)
        rows.append(["truncnorm", repr(r), repr(mu), repr(sigma),
                     repr(as_double(mp.exp(ln_g))), repr(float(ln_g))])
    # The case named in the brief: the naive denominator 1 - Phi(50) underflows... to 1 - 1.
    for r in [0.0, 0.01, 0.1, 1.0, 3.0]:
        ln_g = ln_norm_pdf(mp.mpf(r) + 50) - ln_norm_sf(mp.mpf(50))
        rows.append(["truncnorm", repr(r), repr(-50.0), repr(1.0),
                     repr(as_double(mp.exp(ln_g))), repr(float(ln_g))])

    # Standard normal survival function and density.
    ts = [-40.0, -38.0, -20.0, -10.0, -5.0, -2.0, -1.0, -0.5, -1e-3, -1e-12, 0.0, 1e-12,
          1e-3, 0.5, 1.0, 1.5, 2.0, 3.0, 5.0, 7.0, 7.5, 10.0, 15.0, 20.0, 30.0, 37.0,
          37.5, 38.0, 38.4, 40.0, 50.0, 100.0, 1e3, 1e4, 1e5, 1e6, 1e7, 1e10,
          # Values with full 53-bit mantissas, where a rounded t^2 would show.
          -7.123456789012345, 0.987654321098765, 3.3333333333333335, 8.765432109876543,
          20.987654321098766, 29.999999999999996, 37.12345678901234]
    for t in ts:
        tm = mp.mpf(t)
        ln_q = ln_norm_sf(tm)
        rows.append(["norm_sf", repr(t), "", "", repr(as_double(mp.exp(ln_q))),
                     repr(float(ln_q))])
        ln_p = ln_norm_pdf(tm)
        rows.append(["norm_pdf", repr(t), "", "", repr(as_double(mp.exp(ln_p))),
                     repr(float(ln_p))])

    # Scaled complementary error function, both sides of every branch point.
    xs = [-26.0, -10.0, -5.0, -2.0, -1.0, -0.1, -1e-10, 0.0, 1e-10, 0.1, 0.5, 1.0, 2.0,
          3.0, 4.0, 4.999, 5.0, 5.001, 6.0, 8.0, 10.0, 20.0, 26.0, 26.6, 27.0, 30.0, 50.0,
          100.0, 1e3, 1e4, 1e5, 1e6, 99999999.0, 1e8, 100000001.0, 1e10, 1e15, 1e100,
          1e300,
          -3.3333333333333335, 2.718281828459045, 4.999999999999999, 7.123456789012345,
          14.142135623730951, 26.52468024691358, 123.45678901234568]
    for x in xs:
        v = erfcx(mp.mpf(x))
        rows.append(["erfcx", repr(x), "", "", repr(as_double(v)), repr(float(mp.log(v)))])

    out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "truncnorm_reference.csv")
    with open(out, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["kind", "x1", "x2", "x3", "value", "ln_value"])
        w.writerows(rows)
    print(f"wrote {len(rows)} rows to {out} (mpmath {mp.__version__}, dps {mp.mp.dps})")


if __name__ == "__main__":
    main()

//! The standard normal distribution, accurate in both tails.
//!
//! The truncated Gaussian of the spatial model (method.md §1, eq. 3.5) divides by
//! `1 − Φ(−μ/σ)`. Written naively that denominator cancels to `0` for `μ/σ ≲ −8.3` and
//! underflows for `μ/σ ≲ −38.5`, and the density itself underflows far into its upper tail.
//! The functions here avoid both problems:
//!
//! | function | value | accurate where |
//! |---|---|---|
//! | [`norm_pdf`] | φ(t) = e^(−t²/2) / √(2π) | wherever the result is a normal `f64` |
//! | [`norm_cdf`] | Φ(t) | both tails, no `1 − x` cancellation |
//! | [`norm_sf`] | Q(t) = 1 − Φ(t) | both tails, no `1 − x` cancellation |
//! | [`ln_norm_sf`] | ln Q(t) | all finite `t` up to ≈ 1.9 × 10¹⁵⁴ (where t²/2 overflows) |
//! | [`erfcx`] | e^(x²) erfc(x) | all `x`; overflows to `+∞` only for `x ≲ −26.6` |
//!
//! The building blocks are [`libm::erfc`] (FreeBSD msun, < 1 ulp), a scaled
//! complementary error function [`erfcx`] that never forms the underflowing `erfc(x)` for
//! large `x`, and an `exp(±x²)` that splits `x` so the square is exact (see
//! `exp_scaled_square`): a rounded `x²` would cost `x² · 2⁻⁵³` relative error in the
//! exponential, `3 × 10⁻¹⁴` at `x = 20`.
//!
//! The tests compare every function against 60-digit `mpmath` values in
//! `core/testdata/truncnorm_reference.csv` (generator: `truncnorm_reference.py`).
//!
//! # References
//!
//! * W. J. Cody, "Rational Chebyshev approximations for the error function",
//!   Math. Comp. 23 (1969) 631–637 — the `erfc` behind [`libm::erfc`].
//! * W. H. Press et al., *Numerical Recipes*, 3rd ed., §5.2 (modified Lentz method) and §6.2
//!   (the continued fraction of `erfc`).
//! * S. G. Johnson, "Faddeeva package" (MIT, 2012), for the `erfcx` name and interface.

/// 1 / √(2π).
const FRAC_1_SQRT_2PI: f64 = 0.398_942_280_401_432_7;
/// 1 / √π.
const FRAC_1_SQRT_PI: f64 = 0.564_189_583_547_756_3;
/// Below this `x`, [`erfcx`] is `exp(x²) · erfc(x)`; from here on the continued fraction,
/// which needs 18 terms at `x = 5` and fewer beyond.
const ERFCX_CF_FROM: f64 = 5.0;
/// From here on [`erfcx`] is `1 / (x √π)`: the next term of the asymptotic series,
/// `−1 / (2x²)`, is below 2⁻⁵⁶.
const ERFCX_ASYMPTOTIC_FROM: f64 = 1e9;
/// Upper bound on continued-fraction terms; 18 are needed at [`ERFCX_CF_FROM`].
const ERFCX_CF_MAX_TERMS: usize = 64;

/// `exp(c · x²)` for `c` a power of two (here `1` or `−1/2`), without the rounding error of
/// a computed `x²`.
///
/// `x` is split as `hi + lo`, `hi` with 26 significant bits, so `hi²` and `c · hi²` are
/// exact; then `x² = hi² + lo · (x + hi)` and `exp(c x²) = exp(c hi²) · exp(c lo (x + hi))`,
/// the second factor's argument being small. Error: a few ulp.
fn exp_scaled_square(x: f64, c: f64) -> f64 {
    if !x.is_finite() || x.abs() > 1e10 {
        // Overflows or underflows anyway (or is NaN).
        return (c * x * x).exp();
    }
    // Keep the sign, the exponent and the top 25 stored mantissa bits.
    let hi = f64::from_bits(x.to_bits() & 0xFFFF_FFFF_F800_0000);
    let lo = x - hi;
    (c * hi * hi).exp() * (c * lo * (x + hi)).exp()
}

/// Standard normal probability density φ(t) = e^(−t²/2) / √(2π).
///
/// # Arguments
/// * `t` — a standard score (dimensionless).
///
/// # Returns
/// φ(t), to a few ulp wherever it is a normal `f64` (`|t| ≲ 37.5`); `0` beyond `|t| ≈ 38.6`;
/// `NaN` for `NaN`.
///
/// # Complexity
/// O(1): two `exp` calls.
///
/// # Example
/// ```
/// use sarex_core::special::norm_pdf;
/// assert_eq!(norm_pdf(0.0), 0.398_942_280_401_432_7);
/// assert!((norm_pdf(1.0) - 0.241_970_724_519_143_37).abs() < 1e-16);
/// ```
#[must_use]
pub fn norm_pdf(t: f64) -> f64 {
    exp_scaled_square(t, -0.5) * FRAC_1_SQRT_2PI
}

/// Standard normal survival function Q(t) = 1 − Φ(t) = erfc(t/√2) / 2.
///
/// For `t ≥ 0` it is evaluated as `e^(−t²/2) · erfcx(t/√2) / 2`: the exponential is taken
/// from the exact `t`, and [`erfcx`] is insensitive to the rounding of `t/√2`, so the result
/// stays relatively accurate deep into the upper tail (plain `erfc(t/√2)` would carry a
/// relative error of about `t² · 2⁻⁵³` from the rounded argument). For `t < 0`, Q(t) ≥ 1/2
/// and `erfc` is used directly. No `1 − Φ` cancellation occurs anywhere.
///
/// # Arguments
/// * `t` — a standard score (dimensionless).
///
/// # Returns
/// Q(t) ∈ [0, 1]: relatively accurate to ~1e-15 where it is a normal `f64` (`t ≲ 37.5`),
/// `0` beyond `t ≈ 38.5`; `NaN` for `NaN`.
///
/// # Complexity
/// O(1); at most 18 continued-fraction terms inside [`erfcx`].
///
/// # Example
/// ```
/// use sarex_core::special::norm_sf;
/// assert_eq!(norm_sf(0.0), 0.5);
/// // 1 − Φ(10) is 7.6e-24: far below what 1.0 − Φ(10) can resolve.
/// assert!((norm_sf(10.0) / 7.619_853_024_160_526_6e-24 - 1.0).abs() < 1e-14);
/// ```
#[must_use]
pub fn norm_sf(t: f64) -> f64 {
    if t >= 0.0 {
        0.5 * exp_scaled_square(t, -0.5) * erfcx(t * std::f64::consts::FRAC_1_SQRT_2)
    } else {
        // Also reached by t = NaN (comparisons are false): erfc(NaN) = NaN.
        0.5 * libm::erfc(t * std::f64::consts::FRAC_1_SQRT_2)
    }
}

/// Standard normal cumulative distribution function Φ(t) = Q(−t).
///
/// Accurate in the lower tail (where Φ is tiny) for the same reasons as [`norm_sf`].
///
/// # Arguments
/// * `t` — a standard score (dimensionless).
///
/// # Returns
/// Φ(t) ∈ [0, 1]; `NaN` for `NaN`.
///
/// # Complexity
/// O(1).
///
/// # Example
/// ```
/// use sarex_core::special::norm_cdf;
/// assert_eq!(norm_cdf(0.0), 0.5);
/// assert!((norm_cdf(-10.0) / 7.619_853_024_160_526_6e-24 - 1.0).abs() < 1e-14);
/// ```
#[must_use]
pub fn norm_cdf(t: f64) -> f64 {
    norm_sf(-t)
}

/// Natural logarithm of the standard normal survival function, ln Q(t).
///
/// Q(t) underflows at `t ≈ 38.5` but its logarithm is perfectly representable, and the
/// truncated Gaussian (eq. 3.5) needs it for very negative `μ/σ`:
///
/// * `t ≥ 0`: `ln Q(t) = −t²/2 + ln(erfcx(t/√2) / 2)`; both terms are negative, so there is
///   no cancellation, and [`erfcx`] is never small enough to underflow.
/// * `t < 0`: `ln Q(t) = ln_1p(−Q(−t))`, with `Q(−t) < 1/2`; relatively accurate even when
///   the result is tiny (e.g. `−7.6e-24` at `t = −10`).
///
/// # Arguments
/// * `t` — a standard score (dimensionless).
///
/// # Returns
/// ln Q(t) ≤ 0, relatively accurate to ~1e-15 for all finite `t` below ≈ 1.9 × 10¹⁵⁴
/// (`−∞` above, where `t²/2` overflows); `0` at `−∞`, `−∞` at `+∞`, `NaN` for `NaN`.
///
/// # Complexity
/// O(1).
///
/// # Example
/// ```
/// use sarex_core::special::ln_norm_sf;
/// assert_eq!(ln_norm_sf(0.0), -std::f64::consts::LN_2);
/// // Q(1e6) = exp(−5e11 − 14.73…): the logarithm is an ordinary number.
/// assert!((ln_norm_sf(1e6) / -500_000_000_014.734_44 - 1.0).abs() < 1e-15);
/// ```
#[must_use]
pub fn ln_norm_sf(t: f64) -> f64 {
    if t >= 0.0 {
        // (0.5 t)·t rather than 0.5·(t·t): overflows later, and the halving is exact.
        -(0.5 * t) * t + (0.5 * erfcx(t * std::f64::consts::FRAC_1_SQRT_2)).ln()
    } else {
        // NaN also lands here and stays NaN.
        (-norm_sf(-t)).ln_1p()
    }
}

/// Scaled complementary error function erfcx(x) = e^(x²) · erfc(x).
///
/// erfc(x) underflows at `x ≈ 26.5`, but erfcx(x) ≈ 1 / (x √π) decays only like `1/x`, so
/// `ln erfc(x) = −x² + ln erfcx(x)` stays computable. Evaluation by range:
///
/// | range | method |
/// |---|---|
/// | `x < 0` | `2 e^(x²) − erfcx(−x)` (no cancellation: the first term is ≥ 2, the second ≤ 1) |
/// | `0 ≤ x < 5` | `e^(x²) · erfc(x)`, `erfc` from [`libm::erfc`], `e^(x²)` with an exact square |
/// | `5 ≤ x < 10⁹` | Laplace's continued fraction, by the modified Lentz method: |
/// | | erfcx(x) = (1/√π) / (x + (1/2) / (x + (2/2) / (x + (3/2) / (x + …)))) |
/// | `x ≥ 10⁹` | `1 / (x √π)`, the leading term of the asymptotic series |
///
/// # Arguments
/// * `x` — any `f64`.
///
/// # Returns
/// erfcx(x) > 0, relatively accurate to a few ulp; `+∞` for `x ≲ −26.6` (overflow);
/// `1` at `0`, `0` at `+∞`, `NaN` for `NaN`.
///
/// # Complexity
/// O(1): at most 18 continued-fraction terms (the count falls as `x` grows).
///
/// # Example
/// ```
/// use sarex_core::special::erfcx;
/// assert_eq!(erfcx(0.0), 1.0);
/// // erfc(30) = 2.6e-393 underflows; erfcx(30) does not.
/// assert!((erfcx(30.0) / 0.018_795_888_861_416_751 - 1.0).abs() < 1e-15);
/// ```
#[must_use]
pub fn erfcx(x: f64) -> f64 {
    if x.is_nan() {
        x
    } else if x < 0.0 {
        // Reflection: erfc(−x) = 2 − erfc(x). Overflows to +∞ once x² > ln(f64::MAX / 2).
        2.0 * exp_scaled_square(x, 1.0) - erfcx(-x)
    } else if x < ERFCX_CF_FROM {
        exp_scaled_square(x, 1.0) * libm::erfc(x)
    } else if x < ERFCX_ASYMPTOTIC_FROM {
        FRAC_1_SQRT_PI / erfc_continued_fraction(x)
    } else {
        // Also +∞ → 0.
        FRAC_1_SQRT_PI / x
    }
}

/// The denominator `x + (1/2)/(x + (2/2)/(x + (3/2)/(x + …)))` of erfcx's continued fraction,
/// by the modified Lentz method; for `x ≥ 5`, where every partial denominator is positive.
fn erfc_continued_fraction(x: f64) -> f64 {
    let mut f = x;
    let mut c = x;
    let mut d = 0.0;
    for k in 1..=ERFCX_CF_MAX_TERMS {
        let a = 0.5 * k as f64;
        d = 1.0 / (x + a * d);
        c = x + a / c;
        let delta = c * d;
        f *= delta;
        if (delta - 1.0).abs() <= f64::EPSILON {
            break;
        }
    }
    f
}

/// The mpmath reference table shared by the tests of this module and of `spatial`.
#[cfg(test)]
pub(crate) mod reference {
    /// One row of `testdata/truncnorm_reference.csv`.
    pub(crate) struct Reference {
        pub kind: String,
        pub x: [f64; 3],
        pub value: f64,
        pub ln_value: f64,
    }

    /// The 60-digit mpmath reference table (see `testdata/truncnorm_reference.py`).
    pub(crate) fn reference_table() -> Vec<Reference> {
        let text = include_str!("../testdata/truncnorm_reference.csv");
        let parse = |s: &str| -> f64 {
            if s.is_empty() {
                f64::NAN
            } else {
                s.parse().unwrap_or_else(|_| panic!("bad number {s:?}"))
            }
        };
        text.lines()
            .skip(1)
            .filter(|l| !l.is_empty())
            .map(|line| {
                let f: Vec<&str> = line.split(',').collect();
                assert_eq!(f.len(), 6, "bad row {line:?}");
                Reference {
                    kind: f[0].to_owned(),
                    x: [parse(f[1]), parse(f[2]), parse(f[3])],
                    value: parse(f[4]),
                    ln_value: parse(f[5]),
                }
            })
            .collect()
    }

    /// Relative error of `got` against `want`; 0 when both are equal (including both 0).
    pub(crate) fn rel_err(got: f64, want: f64) -> f64 {
        if got == want {
            0.0
        } else {
            ((got - want) / want).abs()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::reference::{Reference, reference_table, rel_err};
    use super::*;

    fn rows(kind: &str) -> Vec<Reference> {
        let rows: Vec<_> = reference_table().into_iter().filter(|r| r.kind == kind).collect();
        assert!(!rows.is_empty(), "no {kind} rows in the reference table");
        rows
    }

    #[test]
    fn erfcx_matches_mpmath() {
        let mut worst = 0.0_f64;
        for r in rows("erfcx") {
            let x = r.x[0];
            let got = erfcx(x);
            let e = rel_err(got, r.value);
            worst = worst.max(e);
            assert!(e < 1e-14, "erfcx({x}) = {got:e}, want {:e} (rel {e:e})", r.value);
        }
        eprintln!("erfcx: worst relative error {worst:e}");
    }

    #[test]
    fn erfcx_special_values() {
        assert_eq!(erfcx(0.0), 1.0);
        assert_eq!(erfcx(f64::INFINITY), 0.0);
        assert_eq!(erfcx(-30.0), f64::INFINITY);
        assert!(erfcx(f64::NAN).is_nan());
        // Continuity across the branch points.
        for b in [ERFCX_CF_FROM, ERFCX_ASYMPTOTIC_FROM] {
            let below = erfcx(b * (1.0 - f64::EPSILON));
            let at = erfcx(b);
            assert!(rel_err(below, at) < 1e-15, "jump at {b}: {below:e} vs {at:e}");
        }
    }

    #[test]
    fn norm_sf_and_pdf_match_mpmath() {
        let mut worst = 0.0_f64;
        for kind in ["norm_sf", "norm_pdf"] {
            for r in rows(kind) {
                let t = r.x[0];
                let got = if kind == "norm_sf" {
                    norm_sf(t)
                } else {
                    norm_pdf(t)
                };
                if r.value == 0.0 {
                    // Below the normal range: only require that we underflow too.
                    assert!(got < f64::MIN_POSITIVE, "{kind}({t}) = {got:e}");
                    continue;
                }
                let e = rel_err(got, r.value);
                worst = worst.max(e);
                assert!(e < 1e-14, "{kind}({t}) = {got:e}, want {:e}", r.value);
            }
        }
        eprintln!("norm_sf, norm_pdf: worst relative error {worst:e}");
    }

    #[test]
    fn norm_cdf_is_reflected_sf() {
        for r in rows("norm_sf") {
            let t = r.x[0];
            assert_eq!(norm_cdf(-t).to_bits(), norm_sf(t).to_bits());
        }
        // And the two sum to one where neither is tiny.
        for t in [-3.0, -0.7, 0.0, 0.2, 1.5, 4.0] {
            assert!((norm_cdf(t) + norm_sf(t) - 1.0).abs() < 2.0 * f64::EPSILON);
        }
    }

    #[test]
    fn ln_norm_sf_matches_mpmath() {
        let mut worst = 0.0_f64;
        for r in rows("norm_sf") {
            let t = r.x[0];
            let got = ln_norm_sf(t);
            if r.ln_value.abs() < f64::MIN_POSITIVE {
                // ln Q(t) ≈ −Φ(t) is itself below the normal range (t ≲ −37.5).
                assert!(got.abs() < f64::MIN_POSITIVE, "ln_norm_sf({t}) = {got:e}");
                continue;
            }
            let e = rel_err(got, r.ln_value);
            worst = worst.max(e);
            assert!(e < 1e-14, "ln_norm_sf({t}) = {got:e}, want {:e}", r.ln_value);
        }
        eprintln!("ln_norm_sf: worst relative error {worst:e}");
        assert_eq!(ln_norm_sf(f64::INFINITY), f64::NEG_INFINITY);
        assert_eq!(ln_norm_sf(f64::NEG_INFINITY), 0.0);
        assert!(ln_norm_sf(f64::NAN).is_nan());
    }
}

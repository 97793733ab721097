//! Hot loops compiled a second time for wider vector instructions, chosen when the program
//! runs.
//!
//! The project builds for x86-64's baseline instruction set (SSE2: two `f64` lanes), so one
//! binary runs on any x86-64 machine. [`wide`] runs a closure from a copy of itself compiled
//! with AVX2 (four lanes) when the CPU has it: the closure and what it inlines are vectorised
//! twice as wide, with the same operations in the same order. Rust never fuses a multiply
//! and an add unless asked (`mul_add`), and a lane of a vector operation rounds as the scalar
//! operation does, so the results are the same bits on every machine; only the speed
//! differs. The value iteration's sweeps and input checks, the value map's normalisation and
//! the policy's reward fill run through it (`sarex bench decide` at 128²: the p99 decision
//! about half as long, the same sweeps).

// (the one unsafe block of the crate: calling the AVX2 copy after checking the CPU has AVX2)
#![allow(unsafe_code)]

use std::sync::atomic::{AtomicBool, Ordering};

/// Whether [`wide`] may take the AVX2 copy (see [`set_wide`]).
static WIDE: AtomicBool = AtomicBool::new(true);

/// Allows (`true`, the default) or forbids [`wide`]'s AVX2 copies in this process, from the
/// next call on: a benchmark's baseline row, or a test comparing both. Results do not depend
/// on it.
pub fn set_wide(allowed: bool) {
    WIDE.store(allowed, Ordering::Relaxed);
}

/// Runs `f` compiled for AVX2 if this CPU has it, else as built. Put the whole loop inside
/// `f` (a call per element would pay the check each time and inline nothing), and pass `f` as
/// `#[inline(always)] || …`: a closure left out of line stays baseline code and the AVX2 copy
/// is only a jump to it. What `f` calls is compiled for AVX2 only where it is inlined into
/// `f`, as the `#[inline(always)]` row kernels of [`crate::mdp`] are.
#[inline(always)]
pub fn wide<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        if WIDE.load(Ordering::Relaxed) && std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked on the line above), which is all that
            // calling a function compiled for it requires.
            return unsafe { avx2(f) };
        }
    }
    f()
}

/// Lanes [`for_each_in_lanes`] spreads a reduction over.
pub const LANES: usize = 4;

/// Calls `take(lane, value, flag)` for every pair of `values` and `flags`, the i-th pair in lane
/// i mod [`LANES`] (the tail's in lane 0): a reduction kept in `LANES` accumulators, one per
/// lane, with selects rather than early exits, vectorises, where one accumulator would chain
/// every cell on the last. Merge the lanes after; the result is the serial one wherever the
/// reduction does not depend on the order (minimum, maximum, and, or).
#[inline(always)]
pub fn for_each_in_lanes(values: &[f64], flags: &[bool], mut take: impl FnMut(usize, f64, bool)) {
    let (chunks, chunk_flags) = (values.chunks_exact(LANES), flags.chunks_exact(LANES));
    let (tail, tail_flags) = (chunks.remainder(), chunk_flags.remainder());
    for (v, f) in chunks.zip(chunk_flags) {
        for lane in 0..LANES {
            take(lane, v[lane], f[lane]);
        }
    }
    for (&v, &f) in tail.iter().zip(tail_flags) {
        take(0, v, f);
    }
}

/// `f()` with AVX2 enabled for the code inlined into it.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wide_returns_what_the_closure_returns_bit_for_bit() {
        // The same reduction and element-wise arithmetic as scalar code, through the wide
        // path (AVX2 on this machine if it has it) and as built: equal bits, including the
        // rounding of each multiply and add (no fusing).
        let xs: Vec<f64> = (0..1031)
            .map(|i| (f64::from(i) * 0.37).sin() * 1e3 + 0.1)
            .collect();
        let ys: Vec<f64> = (0..1031).map(|i| (f64::from(i) * 0.11).cos() / 7.0).collect();
        let kernel = || {
            let out: Vec<f64> = xs.iter().zip(&ys).map(|(x, y)| x * y + 0.3 * x - y).collect();
            let top = out.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            (out, top)
        };
        let (wide_out, wide_top) = wide(kernel);
        let (out, top) = kernel();
        assert_eq!(wide_top.to_bits(), top.to_bits());
        assert!(wide_out.iter().zip(&out).all(|(a, b)| a.to_bits() == b.to_bits()));
        let scalar: Vec<f64> = (0..xs.len())
            .map(|i| {
                let p = xs[i] * ys[i];
                let q = 0.3 * xs[i];
                p + q - ys[i]
            })
            .collect();
        assert!(out.iter().zip(&scalar).all(|(a, b)| a.to_bits() == b.to_bits()));
    }
}

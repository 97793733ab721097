//! A household world with ground truth, for tests, benchmarks and offline experiments.
//!
//! Everything here is deterministic for a given seed (ChaCha8 streams, never the thread RNG):
//!
//! - [`vocabulary`]: object classes, concepts, which classes each concept uses (the
//!   ground-truth affordance structure) and where they sit relative to each other (the
//!   ground-truth spatial relations);
//! - [`scenes`]: labelled scenes sampled from a vocabulary (the training data of
//!   [`crate::semantics`]);
//! - [`world`]: grid maps of rooms with walls, doorways and furniture, with objects placed on
//!   the furniture from the vocabulary's relations;
//! - [`demos`]: expert demonstrations on such a map that follow the optimal policy for a known
//!   ground-truth weight vector ω*, with epsilon noise.

pub mod demos;
pub mod scenes;
pub mod vocabulary;
pub mod world;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The random stream every generator uses: ChaCha8, so a seed gives the same data on every
/// platform and with every version of this crate's dependencies.
pub(crate) fn rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

/// A standard normal deviate (Box–Muller on two uniforms from the generator's stream).
pub(crate) fn standard_normal(rng: &mut impl rand::Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

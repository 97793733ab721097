//! # sarex-core: the SAREx method
//!
//! Semantic, affordance-based robot exploration, as stated in `shared/reference/method.md`:
//!
//! | module | method.md | what it holds |
//! |---|---|---|
//! | [`special`] | §1 | the normal distribution's tails, computed without cancellation |
//! | [`spatial`] | §1, eq. 3.1–3.6 | pairwise distance statistics, truncated Gaussian, value maps |
//! | [`affordance`] | §2, eq. 3.7–3.23 | the object–affordance matrix M = (X⁺Y)ᵀ and its queries |
//! | [`semantics`] | §1–2 | a named vocabulary over both models: the `model.json` file |
//! | [`costmap`] | §3 | exact Euclidean distance transform, costmaps, the normalised basis |
//! | [`mdp`] | §4 | grid MDP, stencil value iteration, policy evaluation, visitation |
//! | [`irl`] | §4 | LfD-IRL (the seed's algorithm 1), projection and max-ent baselines, metrics |
//! | [`search`] | §6 | the belief over each target's position, absence, what the camera saw, object-search metrics |
//! | [`generate`] | — | a household world with ground truth: scenes, maps, demonstrations |
//! | [`parallel`] | — | tasks spread over every thread of a pool (the stages' per-frame work) |
//! | [`simd`] | — | hot loops compiled again for AVX2 and chosen at run time (the same bits) |
//!
//! Nothing here depends on IPC: the pipeline stages adapt payloads to these types.

pub mod affordance;
pub mod costmap;
pub mod generate;
pub mod irl;
pub mod mdp;
pub mod parallel;
pub mod search;
pub mod semantics;
pub mod simd;
pub mod spatial;
pub mod special;

//! Labelled scenes sampled from a [`Vocabulary`]: the training data of the semantic models.

use rand::Rng;

use super::vocabulary::{ConceptInfo, Vocabulary};
use crate::semantics::{LabelledScene, SceneObject};

/// Parameters of the scene sampler.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneSampler {
    /// Side of the square room (m) the concepts' anchors are placed in.
    pub room_m: f64,
    /// Most concepts going on in one scene (at least 1).
    pub max_concepts: usize,
    /// Probability of each of two independent distractor objects (a random class at a
    /// random place).
    pub distractor_probability: f64,
    /// Standard deviation (m) of the height noise added to every object.
    pub height_noise_m: f64,
}

impl Default for SceneSampler {
    fn default() -> Self {
        SceneSampler {
            room_m: 6.0,
            max_concepts: 3,
            distractor_probability: 0.25,
            height_noise_m: 0.01,
        }
    }
}

impl SceneSampler {
    /// Samples `count` scenes. Scene k depends only on (`seed`, k), so the first N scenes of a
    /// larger sample are the same as a sample of N.
    pub fn sample(&self, vocabulary: &Vocabulary, count: usize, seed: u64) -> Vec<LabelledScene> {
        (0..count)
            .map(|k| self.sample_one(vocabulary, seed, k as u64))
            .collect()
    }

    /// Scene number `index` of the sample for `seed`.
    pub fn sample_one(&self, vocabulary: &Vocabulary, seed: u64, index: u64) -> LabelledScene {
        let mut rng = super::rng(seed, index);
        let n = vocabulary.concepts.len();
        let wanted = rng.random_range(1..=self.max_concepts.clamp(1, n.max(1)));
        let mut chosen: Vec<usize> = Vec::with_capacity(wanted);
        while chosen.len() < wanted {
            let c = rng.random_range(0..n);
            if !chosen.contains(&c) {
                chosen.push(c);
            }
        }
        let margin = 0.5_f64.min(self.room_m / 4.0);
        let mut objects = Vec::new();
        for &c in &chosen {
            let anchor = [
                rng.random_range(margin..self.room_m - margin),
                rng.random_range(margin..self.room_m - margin),
            ];
            for (class, position) in place_concept(
                vocabulary,
                &vocabulary.concepts[c],
                anchor,
                self.height_noise_m,
                &mut rng,
            ) {
                objects.push(SceneObject {
                    class: vocabulary.classes[class].name.clone(),
                    position,
                });
            }
        }
        for _ in 0..2 {
            if rng.random_bool(self.distractor_probability.clamp(0.0, 1.0)) {
                let class = rng.random_range(0..vocabulary.classes.len());
                let position = [
                    rng.random_range(0.0..self.room_m),
                    rng.random_range(0.0..self.room_m),
                    vocabulary.classes[class].height_m,
                ];
                objects.push(SceneObject {
                    class: vocabulary.classes[class].name.clone(),
                    position,
                });
            }
        }
        LabelledScene {
            objects,
            concepts: chosen
                .iter()
                .map(|&c| vocabulary.concepts[c].name.clone())
                .collect(),
        }
    }
}

/// Places one instance of `concept` with its anchor at planar position `anchor_xy` (m):
/// the anchor, then each member with its probability, at a distance drawn from its
/// N(distance, std) (floored at 1 cm) from its parent, in a uniform direction, at the class's
/// height plus N(0, `height_noise_m`). Returns (class, position) pairs, anchor first.
pub fn place_concept(
    vocabulary: &Vocabulary,
    concept: &ConceptInfo,
    anchor_xy: [f64; 2],
    height_noise_m: f64,
    rng: &mut impl Rng,
) -> Vec<(usize, [f64; 3])> {
    let height = |class: usize, rng: &mut dyn FnMut() -> f64| {
        vocabulary.classes[class].height_m + height_noise_m * rng()
    };
    let mut placed: Vec<(usize, [f64; 3])> = Vec::with_capacity(concept.members.len() + 1);
    let z = height(concept.anchor, &mut || super::standard_normal(rng));
    placed.push((concept.anchor, [anchor_xy[0], anchor_xy[1], z]));
    for member in &concept.members {
        if !rng.random_bool(member.probability.clamp(0.0, 1.0)) {
            continue;
        }
        let parent = placed
            .iter()
            .find(|(class, _)| *class == member.parent)
            .map_or(placed[0].1, |(_, p)| *p);
        let distance = (member.distance_m + member.distance_std_m * super::standard_normal(rng)).max(0.01);
        let angle = rng.random_range(0.0..std::f64::consts::TAU);
        let z = height(member.class, &mut || super::standard_normal(rng));
        placed.push((
            member.class,
            [
                parent[0] + distance * angle.cos(),
                parent[1] + distance * angle.sin(),
                z,
            ],
        ));
    }
    placed
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampling_is_deterministic_and_prefix_stable() {
        let v = Vocabulary::household();
        let sampler = SceneSampler::default();
        let a = sampler.sample(&v, 20, 5);
        assert_eq!(a, sampler.sample(&v, 20, 5));
        assert_eq!(a[..10], sampler.sample(&v, 10, 5)[..]);
        assert_ne!(a, sampler.sample(&v, 20, 6));
    }

    #[test]
    fn every_scene_has_its_concepts_anchor() {
        let v = Vocabulary::household();
        for scene in SceneSampler::default().sample(&v, 200, 1) {
            assert!(!scene.concepts.is_empty());
            for name in &scene.concepts {
                let concept = &v.concepts[v.concept_id(name).unwrap()];
                let anchor = &v.classes[concept.anchor].name;
                assert!(scene.objects.iter().any(|o| &o.class == anchor), "{name}");
            }
        }
    }

    #[test]
    fn fork_plate_distance_follows_the_ground_truth() {
        // Scenes with exactly one eating concept, no distractors: the planar distance from
        // each fork to its plate is drawn from N(0.15, 0.03).
        let v = Vocabulary::household();
        let sampler = SceneSampler {
            max_concepts: 1,
            distractor_probability: 0.0,
            ..SceneSampler::default()
        };
        let mut distances = Vec::new();
        for scene in sampler.sample(&v, 3000, 9) {
            let find = |name: &str| scene.objects.iter().find(|o| o.class == name);
            if let (Some(fork), Some(plate)) = (find("fork"), find("plate")) {
                let d = ((fork.position[0] - plate.position[0]).powi(2)
                    + (fork.position[1] - plate.position[1]).powi(2))
                .sqrt();
                distances.push(d);
            }
        }
        assert!(distances.len() > 200);
        let mean = distances.iter().sum::<f64>() / distances.len() as f64;
        let var = distances.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / distances.len() as f64;
        assert!((mean - 0.15).abs() < 0.005, "mean {mean}");
        assert!((var.sqrt() - 0.03).abs() < 0.005, "std {}", var.sqrt());
    }
}

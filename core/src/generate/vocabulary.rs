//! Object classes and concepts with a ground-truth affordance structure and ground-truth
//! spatial relations.
//!
//! A concept (an activity: eating, working, ...) has an *anchor* — the piece of furniture or
//! appliance it happens at — and *members*, the classes it uses, each present with some
//! probability and placed at a distance drawn from N(distance, distance_std) from its parent
//! (the anchor or another member), in a uniformly random direction. That is the ground truth
//! the learned spatial model (method.md §1) and affordance model (§2) should recover.

use rand::Rng;
use serde::{Deserialize, Serialize};

/// One object class.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassInfo {
    /// Class name, e.g. `"plate"`.
    pub name: String,
    /// Typical height (m) of the object's centroid above the floor.
    pub height_m: f64,
}

/// How one member class of a concept is placed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Member {
    /// Index into [`Vocabulary::classes`].
    pub class: usize,
    /// Probability that a scene of this concept contains the class.
    pub probability: f64,
    /// Class placed relative to: the anchor, or an earlier member of the same concept (if that
    /// member is absent from a scene, the anchor is used instead).
    pub parent: usize,
    /// Mean planar distance (m) from the parent.
    pub distance_m: f64,
    /// Standard deviation (m) of that distance.
    pub distance_std_m: f64,
}

/// One concept (activity) and the classes it uses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConceptInfo {
    /// Concept name, e.g. `"eating"`.
    pub name: String,
    /// Class of the furniture the concept happens at; always present in its scenes.
    pub anchor: usize,
    /// The other classes, in placement order.
    pub members: Vec<Member>,
}

/// A vocabulary: classes, concepts and the ground truth relating them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Vocabulary {
    /// Object classes; a class's index is its id everywhere.
    pub classes: Vec<ClassInfo>,
    /// Concepts; a concept's index is its id everywhere.
    pub concepts: Vec<ConceptInfo>,
}

impl Vocabulary {
    /// The household vocabulary: 29 classes, 6 concepts (eating, drinking, cooking, working,
    /// reading, cleaning). A fork sits about 0.15 m from a plate, a keyboard about 0.3 m from a
    /// monitor, a mouse about 0.25 m from the keyboard.
    pub fn household() -> Vocabulary {
        const CLASSES: [(&str, f64); 29] = [
            ("table", 0.38),
            ("chair", 0.45),
            ("plate", 0.76),
            ("fork", 0.76),
            ("knife", 0.76),
            ("spoon", 0.76),
            ("bowl", 0.78),
            ("glass", 0.82),
            ("cup", 0.80),
            ("mug", 0.81),
            ("bottle", 0.88),
            ("stove", 0.45),
            ("pan", 0.95),
            ("pot", 1.00),
            ("cutting_board", 0.92),
            ("desk", 0.37),
            ("monitor", 1.00),
            ("keyboard", 0.76),
            ("mouse", 0.76),
            ("laptop", 0.80),
            ("notebook", 0.76),
            ("pen", 0.76),
            ("lamp", 1.10),
            ("sofa", 0.40),
            ("book", 0.55),
            ("sink", 0.85),
            ("sponge", 0.92),
            ("detergent", 1.00),
            ("broom", 0.60),
        ];
        let id = |name: &str| {
            CLASSES
                .iter()
                .position(|(n, _)| *n == name)
                .expect("household class names are constants")
        };
        // (member, probability, parent, distance, std)
        type Row = (&'static str, f64, &'static str, f64, f64);
        let concept = |name: &str, anchor: &str, rows: &[Row]| ConceptInfo {
            name: name.to_owned(),
            anchor: id(anchor),
            members: rows
                .iter()
                .map(
                    |&(class, probability, parent, distance_m, distance_std_m)| Member {
                        class: id(class),
                        probability,
                        parent: id(parent),
                        distance_m,
                        distance_std_m,
                    },
                )
                .collect(),
        };
        let concepts = vec![
            concept(
                "eating",
                "table",
                &[
                    ("plate", 0.95, "table", 0.35, 0.08),
                    ("fork", 0.85, "plate", 0.15, 0.03),
                    ("knife", 0.70, "plate", 0.15, 0.03),
                    ("spoon", 0.35, "plate", 0.18, 0.04),
                    ("bowl", 0.30, "plate", 0.25, 0.05),
                    ("chair", 0.80, "table", 0.60, 0.10),
                ],
            ),
            concept(
                "drinking",
                "table",
                &[
                    ("glass", 0.60, "table", 0.40, 0.10),
                    ("bottle", 0.55, "glass", 0.20, 0.05),
                    ("cup", 0.45, "table", 0.40, 0.10),
                    ("mug", 0.30, "table", 0.45, 0.10),
                ],
            ),
            concept(
                "cooking",
                "stove",
                &[
                    ("pan", 0.80, "stove", 0.15, 0.04),
                    ("pot", 0.65, "stove", 0.20, 0.05),
                    ("cutting_board", 0.60, "stove", 0.70, 0.12),
                    ("knife", 0.60, "cutting_board", 0.12, 0.03),
                    ("spoon", 0.50, "pot", 0.20, 0.05),
                    ("bowl", 0.35, "cutting_board", 0.30, 0.06),
                ],
            ),
            concept(
                "working",
                "desk",
                &[
                    ("monitor", 0.90, "desk", 0.25, 0.05),
                    ("keyboard", 0.90, "monitor", 0.30, 0.04),
                    ("mouse", 0.85, "keyboard", 0.25, 0.04),
                    ("laptop", 0.35, "desk", 0.40, 0.08),
                    ("chair", 0.80, "desk", 0.60, 0.10),
                    ("mug", 0.40, "keyboard", 0.35, 0.08),
                    ("notebook", 0.35, "keyboard", 0.30, 0.06),
                    ("pen", 0.45, "notebook", 0.10, 0.03),
                    ("lamp", 0.40, "desk", 0.50, 0.08),
                ],
            ),
            concept(
                "reading",
                "sofa",
                &[
                    ("book", 0.95, "sofa", 0.40, 0.10),
                    ("lamp", 0.60, "sofa", 0.80, 0.12),
                    ("glass", 0.25, "book", 0.35, 0.08),
                    ("notebook", 0.25, "book", 0.25, 0.06),
                    ("mug", 0.30, "book", 0.30, 0.07),
                ],
            ),
            concept(
                "cleaning",
                "sink",
                &[
                    ("sponge", 0.90, "sink", 0.20, 0.05),
                    ("detergent", 0.80, "sponge", 0.15, 0.04),
                    ("broom", 0.45, "sink", 0.90, 0.15),
                    ("bowl", 0.30, "sink", 0.25, 0.06),
                    ("plate", 0.25, "sink", 0.30, 0.06),
                ],
            ),
        ];
        let classes = CLASSES
            .iter()
            .map(|&(name, height_m)| ClassInfo {
                name: name.to_owned(),
                height_m,
            })
            .collect();
        Vocabulary { classes, concepts }
    }

    /// A random vocabulary of `classes` classes and `concepts` concepts (for benchmarks and
    /// scale tests): concept c is anchored at class c mod `classes`, and uses 3 to 8 other
    /// classes placed 0.1–1.0 m from the anchor or an earlier member.
    ///
    /// Returns `None` when `classes` < 2 or `concepts` = 0.
    pub fn synthetic(classes: usize, concepts: usize, seed: u64) -> Option<Vocabulary> {
        if classes < 2 || concepts == 0 {
            return None;
        }
        let mut rng = super::rng(seed, 7);
        let classes_info = (0..classes)
            .map(|i| ClassInfo {
                name: format!("class{i:03}"),
                height_m: rng.random_range(0.0..1.5),
            })
            .collect();
        let concepts_info = (0..concepts)
            .map(|c| {
                let anchor = c % classes;
                let wanted = rng.random_range(3..=8).min(classes - 1);
                let mut chosen: Vec<usize> = Vec::with_capacity(wanted);
                while chosen.len() < wanted {
                    let class = rng.random_range(0..classes);
                    if class != anchor && !chosen.contains(&class) {
                        chosen.push(class);
                    }
                }
                let members = chosen
                    .iter()
                    .enumerate()
                    .map(|(k, &class)| {
                        let parent = if k == 0 || rng.random_bool(0.5) {
                            anchor
                        } else {
                            chosen[rng.random_range(0..k)]
                        };
                        let distance_m = rng.random_range(0.1..1.0);
                        Member {
                            class,
                            probability: rng.random_range(0.3..0.95),
                            parent,
                            distance_m,
                            distance_std_m: 0.1 * distance_m + 0.02,
                        }
                    })
                    .collect();
                ConceptInfo {
                    name: format!("concept{c:02}"),
                    anchor,
                    members,
                }
            })
            .collect();
        Some(Vocabulary {
            classes: classes_info,
            concepts: concepts_info,
        })
    }

    /// Index of the class called `name`.
    pub fn class_id(&self, name: &str) -> Option<usize> {
        self.classes.iter().position(|c| c.name == name)
    }

    /// Index of the concept called `name`.
    pub fn concept_id(&self, name: &str) -> Option<usize> {
        self.concepts.iter().position(|c| c.name == name)
    }

    /// Class names in id order.
    pub fn class_names(&self) -> Vec<String> {
        self.classes.iter().map(|c| c.name.clone()).collect()
    }

    /// Concept names in id order.
    pub fn concept_names(&self) -> Vec<String> {
        self.concepts.iter().map(|c| c.name.clone()).collect()
    }

    /// The ground-truth object–affordance matrix (n × m, row-major): entry (j, i) is the
    /// probability that a scene of concept j contains class i (1 for the anchor).
    pub fn affordance_truth(&self) -> Vec<Vec<f64>> {
        self.concepts
            .iter()
            .map(|concept| {
                let mut row = vec![0.0; self.classes.len()];
                row[concept.anchor] = 1.0;
                for member in &concept.members {
                    row[member.class] = member.probability;
                }
                row
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn household_meets_the_vocabulary_floor() {
        let v = Vocabulary::household();
        assert!(v.classes.len() >= 20);
        assert!(v.concepts.len() >= 6);
        for name in ["eating", "drinking", "cooking", "working", "reading", "cleaning"] {
            assert!(v.concept_id(name).is_some(), "{name}");
        }
        let plate = v.class_id("plate").unwrap();
        let fork = v.concept_id("eating").map(|c| &v.concepts[c].members).unwrap();
        let fork = fork.iter().find(|m| v.classes[m.class].name == "fork").unwrap();
        assert_eq!(fork.parent, plate);
        assert!((fork.distance_m - 0.15).abs() < 1e-12);
    }

    #[test]
    fn members_are_placed_after_their_parent() {
        for v in [Vocabulary::household(), Vocabulary::synthetic(50, 12, 3).unwrap()] {
            for concept in &v.concepts {
                for (k, member) in concept.members.iter().enumerate() {
                    let earlier = concept.members[..k].iter().any(|m| m.class == member.parent);
                    assert!(member.parent == concept.anchor || earlier, "{}", concept.name);
                    assert_ne!(member.class, concept.anchor);
                }
            }
        }
    }

    #[test]
    fn synthetic_is_deterministic_per_seed() {
        let a = Vocabulary::synthetic(50, 8, 11).unwrap();
        assert_eq!(a, Vocabulary::synthetic(50, 8, 11).unwrap());
        assert_ne!(a, Vocabulary::synthetic(50, 8, 12).unwrap());
        assert!(Vocabulary::synthetic(1, 3, 0).is_none());
    }
}

//! Grid maps of rooms with walls, doorways and furniture, and the household objects placed
//! on and around the furniture from the vocabulary's ground-truth relations.
//!
//! Conventions (shared with [`crate::costmap`] and [`crate::mdp`]): cells are row-major,
//! index = row · width + col; cell (col, row) has its centre at
//! ((col + 0.5) · resolution, (row + 0.5) · resolution) in the map frame, whose origin is the
//! map's corner.

use std::collections::VecDeque;

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::scenes::place_concept;
use super::vocabulary::Vocabulary;

/// Size and layout parameters of a generated world.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldSpec {
    /// Map width in cells (at least 16).
    pub width: usize,
    /// Map height in cells (at least 16).
    pub height: usize,
    /// Cell side (m).
    pub resolution_m: f64,
    /// Place every member of each room's concept (instead of each with its probability):
    /// a household where every activity's objects are all there to be found.
    #[serde(default)]
    pub complete_concepts: bool,
    /// With `complete_concepts`: the probability that each member object is left out, on
    /// its own (the anchor stays). The objects a room's activity needs are then each there
    /// with probability 1 − `drop_probability`, and the world's objects are the ground truth
    /// of which are. 0 places every member; no random number is drawn for it then, so worlds
    /// of `drop_probability` 0 are those of earlier versions.
    #[serde(default)]
    pub drop_probability: f64,
}

impl Default for WorldSpec {
    fn default() -> Self {
        WorldSpec {
            width: 64,
            height: 64,
            resolution_m: 0.125,
            complete_concepts: false,
            drop_probability: 0.0,
        }
    }
}

impl WorldSpec {
    /// The simulator's household: every member of each room's activity placed, each left
    /// out with `drop_probability` (what the sensor bridge simulates and the oracle knows).
    pub fn complete(width: usize, height: usize, resolution_m: f64, drop_probability: f64) -> WorldSpec {
        WorldSpec {
            width,
            height,
            resolution_m,
            complete_concepts: true,
            drop_probability,
        }
    }
}

/// A piece of furniture: an axis-aligned block of occupied cells at which a concept happens.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Furniture {
    /// Vocabulary class of the furniture (the concept's anchor).
    pub class: usize,
    /// Concept that happens here.
    pub concept: usize,
    /// First column, first row, and one past the last column and row, of the block.
    pub cells: [usize; 4],
    /// Height of the top surface (m): below the centroid of every object the concept places.
    pub height_m: f64,
}

/// An object placed in the world.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlacedObject {
    /// Vocabulary class.
    pub class: usize,
    /// Position (m) in the map frame.
    pub position: [f64; 3],
}

/// A generated world: occupancy, furniture, objects.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct World {
    /// Map width in cells.
    pub width: usize,
    /// Map height in cells.
    pub height: usize,
    /// Cell side (m).
    pub resolution_m: f64,
    /// Occupancy, row-major: walls, furniture, and free cells not reachable from the rest.
    pub occupied: Vec<bool>,
    /// Furniture, one per room.
    pub furniture: Vec<Furniture>,
    /// Objects, anchors first for each piece of furniture.
    pub objects: Vec<PlacedObject>,
}

/// Why a world could not be generated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WorldError {
    /// The map is smaller than 16 × 16 cells or the resolution is not positive.
    #[error(
        "a world needs at least 16 x 16 cells and a positive resolution (got {width} x {height} at {resolution_m} m)"
    )]
    TooSmall {
        /// Requested width.
        width: usize,
        /// Requested height.
        height: usize,
        /// Requested resolution.
        resolution_m: f64,
    },
    /// The vocabulary has no concept to furnish a room with.
    #[error("the vocabulary has no concepts")]
    NoConcepts,
}

impl World {
    /// Generates a world: outer walls, an interior wall splitting the map into a left and a
    /// right part and a second wall splitting the right part (three rooms), doorways 1 m wide
    /// (at least 3 cells), and in each room one piece of furniture of a distinct concept
    /// (chosen at random) with that concept's objects placed around it. Free cells not
    /// connected to the largest free region are marked occupied, so every free cell is
    /// reachable.
    pub fn generate(vocabulary: &Vocabulary, spec: &WorldSpec, seed: u64) -> Result<World, WorldError> {
        let (w, h, res) = (spec.width, spec.height, spec.resolution_m);
        if w < 16 || h < 16 || !(res > 0.0 && res.is_finite()) {
            return Err(WorldError::TooSmall {
                width: w,
                height: h,
                resolution_m: res,
            });
        }
        if vocabulary.concepts.is_empty() {
            return Err(WorldError::NoConcepts);
        }
        let mut rng = super::rng(seed, 1 << 32);
        let mut occupied = vec![false; w * h];
        let block = |c0: usize, r0: usize, c1: usize, r1: usize, occupied: &mut Vec<bool>| {
            for row in r0..r1.min(h) {
                for col in c0..c1.min(w) {
                    occupied[row * w + col] = true;
                }
            }
        };
        // Outer walls.
        block(0, 0, w, 1, &mut occupied);
        block(0, h - 1, w, h, &mut occupied);
        block(0, 0, 1, h, &mut occupied);
        block(w - 1, 0, w, h, &mut occupied);
        // Interior walls with doorways.
        let door = ((1.0 / res).ceil() as usize).max(3);
        let split_col = rng.random_range(w * 2 / 5..=w * 3 / 5);
        let split_row = rng.random_range(h * 2 / 5..=h * 3 / 5);
        block(split_col, 0, split_col + 1, h, &mut occupied);
        block(split_col + 1, split_row, w, split_row + 1, &mut occupied);
        let open = |cells: Vec<usize>, occupied: &mut Vec<bool>| {
            for s in cells {
                occupied[s] = false;
            }
        };
        // A doorway is cut short at the end of its wall when the wall is shorter than a door
        // (a small world of fine cells; the subtraction must not underflow there either).
        let door_on_column = |lo: usize, hi: usize, rng: &mut rand_chacha::ChaCha8Rng| {
            let start = rng.random_range(lo + 1..hi.saturating_sub(door).max(lo + 2));
            (start..(start + door).min(hi))
                .map(move |row| row * w + split_col)
                .collect::<Vec<_>>()
        };
        let d1 = door_on_column(0, split_row, &mut rng);
        let d2 = door_on_column(split_row, h - 1, &mut rng);
        let start = rng.random_range(split_col + 2..(w - 1).saturating_sub(door).max(split_col + 3));
        let d3: Vec<usize> = (start..(start + door).min(w - 1))
            .map(|col| split_row * w + col)
            .collect();
        for d in [d1, d2, d3] {
            open(d, &mut occupied);
        }
        // Rooms as [c0, r0, c1, r1) of their interior.
        let rooms = [
            [1, 1, split_col, h - 1],
            [split_col + 1, 1, w - 1, split_row],
            [split_col + 1, split_row + 1, w - 1, h - 1],
        ];
        let mut concepts: Vec<usize> = (0..vocabulary.concepts.len()).collect();
        for i in (1..concepts.len()).rev() {
            concepts.swap(i, rng.random_range(0..=i));
        }
        let mut furniture = Vec::new();
        let mut objects = Vec::new();
        let clearance = ((0.6 / res).ceil() as usize).max(1);
        for (room, &concept) in rooms.iter().zip(concepts.iter().cycle()) {
            let [c0, r0, c1, r1] = *room;
            let fw = ((1.0 / res).round() as usize).max(2);
            let fh = ((0.6 / res).round() as usize).max(2);
            let (lo_c, hi_c) = (c0 + clearance, c1.saturating_sub(clearance + fw));
            let (lo_r, hi_r) = (r0 + clearance, r1.saturating_sub(clearance + fh));
            if lo_c >= hi_c || lo_r >= hi_r {
                continue; // room too small for furniture with clearance
            }
            let col = rng.random_range(lo_c..hi_c);
            let row = rng.random_range(lo_r..hi_r);
            block(col, row, col + fw, row + fh, &mut occupied);
            let info = &vocabulary.concepts[concept];
            // The top surface: twice the anchor's centroid height, but below the centroid of
            // every member, so the objects placed on it stand on (not inside) the block.
            let lowest_member = info
                .members
                .iter()
                .map(|m| vocabulary.classes[m.class].height_m)
                .fold(f64::INFINITY, f64::min);
            let height_m = (vocabulary.classes[info.anchor].height_m * 2.0)
                .min(lowest_member - 0.02)
                .max(0.3);
            furniture.push(Furniture {
                class: info.anchor,
                concept,
                cells: [col, row, col + fw, row + fh],
                height_m,
            });
            let centre = [
                (col as f64 + fw as f64 / 2.0) * res,
                (row as f64 + fh as f64 / 2.0) * res,
            ];
            let (xmin, ymin) = ((c0 as f64 + 0.5) * res, (r0 as f64 + 0.5) * res);
            let (xmax, ymax) = ((c1 as f64 - 0.5) * res, (r1 as f64 - 0.5) * res);
            let complete;
            let info = if spec.complete_concepts {
                let mut all = info.clone();
                all.members.iter_mut().for_each(|m| m.probability = 1.0);
                complete = all;
                &complete
            } else {
                info
            };
            let placed = place_concept(vocabulary, info, centre, 0.01, &mut rng);
            let drop = if spec.complete_concepts {
                spec.drop_probability.clamp(0.0, 1.0)
            } else {
                0.0
            };
            for (k, (class, mut position)) in placed.into_iter().enumerate() {
                // (k = 0 is the anchor: the furniture stays.)
                if k > 0 && drop > 0.0 && rng.random_bool(drop) {
                    continue;
                }
                // Keep objects inside their room.
                position[0] = position[0].clamp(xmin, xmax);
                position[1] = position[1].clamp(ymin, ymax);
                objects.push(PlacedObject { class, position });
            }
        }
        keep_largest_free_region(w, h, &mut occupied);
        Ok(World {
            width: w,
            height: h,
            resolution_m: res,
            occupied,
            furniture,
            objects,
        })
    }

    /// Number of cells.
    pub fn num_cells(&self) -> usize {
        self.width * self.height
    }

    /// Free (not occupied) cells, as a mask.
    pub fn free(&self) -> Vec<bool> {
        self.occupied.iter().map(|&o| !o).collect()
    }

    /// Centre (m) of cell `s`.
    pub fn cell_centre(&self, s: usize) -> [f64; 2] {
        let (row, col) = (s / self.width, s % self.width);
        [
            (col as f64 + 0.5) * self.resolution_m,
            (row as f64 + 0.5) * self.resolution_m,
        ]
    }

    /// The cell containing planar point `p` (m), if it is on the map.
    pub fn cell_at(&self, p: [f64; 2]) -> Option<usize> {
        let col = (p[0] / self.resolution_m).floor();
        let row = (p[1] / self.resolution_m).floor();
        if col < 0.0 || row < 0.0 || col >= self.width as f64 || row >= self.height as f64 {
            return None;
        }
        Some(row as usize * self.width + col as usize)
    }
}

/// Marks every free cell outside the largest 4-connected free region as occupied.
fn keep_largest_free_region(w: usize, h: usize, occupied: &mut [bool]) {
    let mut label = vec![usize::MAX; w * h];
    let mut sizes = Vec::new();
    let mut queue = VecDeque::new();
    for seed in 0..w * h {
        if occupied[seed] || label[seed] != usize::MAX {
            continue;
        }
        let id = sizes.len();
        let mut size = 0;
        label[seed] = id;
        queue.push_back(seed);
        while let Some(s) = queue.pop_front() {
            size += 1;
            let (row, col) = (s / w, s % w);
            let mut visit = |n: usize| {
                if !occupied[n] && label[n] == usize::MAX {
                    label[n] = id;
                    queue.push_back(n);
                }
            };
            if row > 0 {
                visit(s - w);
            }
            if row + 1 < h {
                visit(s + w);
            }
            if col > 0 {
                visit(s - 1);
            }
            if col + 1 < w {
                visit(s + 1);
            }
        }
        sizes.push(size);
    }
    let Some(largest) = (0..sizes.len()).max_by_key(|&i| (sizes[i], usize::MAX - i)) else {
        return;
    };
    for s in 0..w * h {
        if !occupied[s] && label[s] != largest {
            occupied[s] = true;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reachable(world: &World) -> usize {
        let free = world.free();
        let Some(start) = free.iter().position(|&f| f) else {
            return 0;
        };
        let mut seen = vec![false; free.len()];
        let mut stack = vec![start];
        seen[start] = true;
        let mut count = 0;
        while let Some(s) = stack.pop() {
            count += 1;
            let (row, col) = (s / world.width, s % world.width);
            let mut next = Vec::new();
            if row > 0 {
                next.push(s - world.width);
            }
            if row + 1 < world.height {
                next.push(s + world.width);
            }
            if col > 0 {
                next.push(s - 1);
            }
            if col + 1 < world.width {
                next.push(s + 1);
            }
            for n in next {
                if free[n] && !seen[n] {
                    seen[n] = true;
                    stack.push(n);
                }
            }
        }
        count
    }

    #[test]
    fn worlds_are_walled_connected_and_furnished() {
        let v = Vocabulary::household();
        for seed in 0..10 {
            let world = World::generate(&v, &WorldSpec::default(), seed).unwrap();
            let (w, h) = (world.width, world.height);
            for col in 0..w {
                assert!(world.occupied[col] && world.occupied[(h - 1) * w + col]);
            }
            let free = world.free().iter().filter(|&&f| f).count();
            assert!(free > w * h / 2, "seed {seed}: {free} free cells");
            assert_eq!(reachable(&world), free, "seed {seed}: every free cell reachable");
            assert_eq!(world.furniture.len(), 3, "seed {seed}");
            let concepts: std::collections::BTreeSet<_> = world.furniture.iter().map(|f| f.concept).collect();
            assert_eq!(concepts.len(), 3, "distinct concepts per room");
            for f in &world.furniture {
                assert!(world.objects.iter().any(|o| o.class == f.class));
            }
        }
    }

    /// Found by the pipeline-file fuzz target (`sensor.world_height=16` over the default
    /// file's 0.125 m cells): a wall shorter than a doorway (8 cells) underflowed in the
    /// doorway's placement, a panic in the sensor bridge's start-up. The smallest worlds
    /// `sarex check` accepts (16 cells a side) at the finest and coarsest cells it accepts
    /// generate, walled, with every free cell reachable.
    #[test]
    fn the_smallest_worlds_with_doors_longer_than_their_walls_generate() {
        let v = Vocabulary::household();
        for (w, h, res) in [
            (64, 16, 0.125),
            (16, 16, 0.125),
            (16, 64, 0.01),
            (16, 16, 1.0),
            (17, 16, 0.01),
        ] {
            for seed in 0..8 {
                let spec = WorldSpec::complete(w, h, res, 0.2);
                let world = World::generate(&v, &spec, seed).unwrap();
                assert_eq!((world.width, world.height), (w, h));
                for col in 0..w {
                    assert!(
                        world.occupied[col] && world.occupied[(h - 1) * w + col],
                        "{w}x{h} at {res}"
                    );
                }
                let free = world.free().iter().filter(|&&f| f).count();
                assert_eq!(reachable(&world), free, "{w}x{h} at {res}, seed {seed}");
            }
        }
    }

    #[test]
    fn generation_is_deterministic() {
        let v = Vocabulary::household();
        let spec = WorldSpec::default();
        assert_eq!(World::generate(&v, &spec, 4), World::generate(&v, &spec, 4));
        assert_ne!(World::generate(&v, &spec, 4), World::generate(&v, &spec, 5));
    }

    #[test]
    fn cell_lookup_inverts_cell_centre() {
        let world = World::generate(&Vocabulary::household(), &WorldSpec::default(), 0).unwrap();
        for s in [0, 1, 65, world.num_cells() - 1] {
            assert_eq!(world.cell_at(world.cell_centre(s)), Some(s));
        }
        assert_eq!(world.cell_at([-0.01, 0.0]), None);
        assert!(
            World::generate(
                &Vocabulary::household(),
                &WorldSpec {
                    width: 8,
                    ..WorldSpec::default()
                },
                0
            )
            .is_err()
        );
    }
}

//! A simulated RGB-D camera with a per-pixel segmentation labeller, over a generated
//! household world, and the grid robot that carries it (method.md §5: the sensor frames).
//!
//! # Frames
//!
//! The map frame is the one of [`sarex_core::generate::world`] and [`sarex_core::mdp`]: the
//! origin is the map's corner, x runs along the columns, y along the rows, z up from the floor;
//! cell (col, row) has index `row · width + col` and its centre at
//! ((col + 0.5) · res, (row + 0.5) · res). The yaw turns from +x towards +y, so the four grid
//! moves face
//!
//! | action | cell change | direction | yaw |
//! |---|---|---|---|
//! | forward | row − 1 | −y | −π/2 |
//! | backward | row + 1 | +y | +π/2 |
//! | left | col − 1 | −x | π |
//! | right | col + 1 | +x | 0 |
//!
//! The camera sits `camera_height_m` above the robot's position with its optical axis
//! horizontal along the yaw. Its image has row 0 at the top and column 0 on the left; the
//! camera frame has x to the right (map direction (sin yaw, −cos yaw, 0)), y down and z along
//! the optical axis. Pixel (u, v) covers [u, u + 1) × [v, v + 1), so its centre ray has the
//! normalised coordinates ((u + 0.5 − cx) / fx, (v + 0.5 − cy) / fy) (see [`CameraSpec`]).
//!
//! # Scene
//!
//! [`SimWorld`] extrudes the world's occupancy grid: an occupied cell inside a piece of
//! furniture's block is a box from the floor to the furniture's `height_m`, every other
//! occupied cell a wall [`WALL_HEIGHT_M`] high; the floor is the plane z = 0, and there is no
//! ceiling. Each [`PlacedObject`](sarex_core::generate::world::PlacedObject) is an
//! axis-aligned cube centred at its position ([`object_size_m`] gives the side by class).
//! Walls, furniture, the floor and rays that hit nothing are labelled
//! [`NO_CLASS`]; objects carry their class id
//! ([`SimWorld::with_furniture_labels`] labels furniture with its class too).
//!
//! # Rendering
//!
//! [`SimWorld::render`] casts one ray per pixel, in two passes ([`Camera`] holds the scratch
//! space, so a frame allocates nothing):
//!
//! 1. per image column, the horizontal projection of the column's rays (all pixels of a column
//!    share it) walks the grid with the exact 2-D DDA of Amanatides & Woo (1987), collecting in
//!    order the occupied cells it crosses (entry and exit distance, block height) and the
//!    objects whose footprint it passes through (each object is indexed in every cell its
//!    footprint overlaps), with the interval of the ray inside each footprint. The walk ends
//!    at the map edge, at `max_range_m`, or at the first block that stops even the column's
//!    top ray;
//! 2. per pixel, with the row's slope: the floor, the first collected block whose side the ray
//!    meets below the block's height (at the entry distance) or whose top it meets inside the
//!    cell (a descending ray below the height at the exit distance), and an exact slab test
//!    against each collected object's box; the nearest wins.
//!
//! Every distance is kept as depth along the optical axis: a point at horizontal distance t
//! along the column's ray has depth t / sqrt(1 + x_n²) and height
//! `camera_height_m − y_n · depth`, so the floor is at depth `camera_height_m / y_n` for any
//! column. The cost is O(columns · cells walked + pixels · (blocks + objects) per column),
//! where the per-pixel loop stops at the first block hit.

mod camera;
mod shapes;
#[cfg(test)]
mod tests;
mod traverse;

pub use camera::{
    CONFUSED_CONFIDENCE_FACTOR, Camera, CameraError, CameraSpec, Frame, FrameMut, Noise, RenderError,
};
pub use shapes::{DEFAULT_OBJECT_SIZE_M, object_size_m};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sarex_core::generate::vocabulary::Vocabulary;
use sarex_core::generate::world::{Furniture, World, WorldError, WorldSpec};
use sarex_core::mdp::{Action, GridMdp, MdpError};
use sarex_ipc_types::{NO_CLASS, RobotPose};

/// Height (m) of every wall: occupied cells that are not furniture.
pub const WALL_HEIGHT_M: f64 = 2.5;

/// The robot's planar pose in the map frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Pose {
    /// x (m), along the columns.
    pub x_m: f64,
    /// y (m), along the rows.
    pub y_m: f64,
    /// Heading (rad), from +x towards +y.
    pub yaw_rad: f64,
}

/// An object of the simulated scene: an axis-aligned cube.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimObject {
    /// Vocabulary class id.
    pub class: u16,
    /// Centre (m) in the map frame.
    pub position: [f64; 3],
    /// Side (m) of the cube.
    pub size_m: f64,
}

impl SimObject {
    /// The cube's lower corner (m).
    pub fn min(&self) -> [f64; 3] {
        self.position.map(|p| p - self.size_m / 2.0)
    }

    /// The cube's upper corner (m).
    pub fn max(&self) -> [f64; 3] {
        self.position.map(|p| p + self.size_m / 2.0)
    }
}

/// Why a [`SimWorld`] could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// [`SimWorld::household`]: the world generator refused the size.
    #[error(transparent)]
    World(#[from] WorldError),
    /// The grid has no cell, or its cell side is not a finite positive number.
    #[error("a {width} x {height} grid of {resolution_m} m cells cannot be rendered")]
    InvalidGrid {
        /// Width (cells).
        width: usize,
        /// Height (cells).
        height: usize,
        /// Cell side (m).
        resolution_m: f64,
    },
    /// The occupancy does not have one flag per cell.
    #[error("{actual} occupancy flags, expected width · height = {expected}")]
    OccupancyLength {
        /// `width · height`.
        expected: usize,
        /// Length found.
        actual: usize,
    },
    /// An object's class is not a class of the vocabulary.
    #[error("object {object} has class {class}, but the vocabulary has {num_classes} classes")]
    UnknownClass {
        /// Index of the object in `World::objects`.
        object: usize,
        /// Its class.
        class: usize,
        /// Classes in the vocabulary.
        num_classes: usize,
    },
    /// A piece of furniture's class is not a class of the vocabulary.
    #[error("furniture {furniture} has class {class}, but the vocabulary has {num_classes} classes")]
    UnknownFurnitureClass {
        /// Index of the furniture in `World::furniture`.
        furniture: usize,
        /// Its class.
        class: usize,
        /// Classes in the vocabulary.
        num_classes: usize,
    },
    /// A furniture height or an object position is NaN or infinite.
    #[error("{what} {index} has a non-finite height or position")]
    NonFinite {
        /// `"furniture"` or `"object"`.
        what: &'static str,
        /// Its index.
        index: usize,
    },
    /// The vocabulary has more classes than a `u16` class id can name (NO_CLASS excluded).
    #[error("{num_classes} classes do not fit u16 class ids below NO_CLASS")]
    TooManyClasses {
        /// Classes in the vocabulary.
        num_classes: usize,
    },
    /// Every cell is occupied: the robot has nowhere to stand.
    #[error("the world has no free cell")]
    NoFreeCell,
}

/// The simulated world: the extruded occupancy grid and the objects, ready to be rendered.
#[derive(Debug, Clone)]
pub struct SimWorld {
    width: usize,
    height: usize,
    resolution_m: f64,
    occupied: Vec<bool>,
    /// Top (m) of each cell's block; 0 for a free cell.
    block_height_m: Vec<f64>,
    /// Label of each cell's block: NO_CLASS, or the furniture's class when furniture is labelled.
    block_label: Vec<u16>,
    /// The class of the furniture covering each cell, or NO_CLASS.
    furniture_class: Vec<u16>,
    /// The world's furniture, as generated.
    furniture: Vec<Furniture>,
    objects: Vec<SimObject>,
    /// Objects whose footprint overlaps cell s: `cell_objects[cell_start[s]..cell_start[s + 1]]`.
    cell_start: Vec<u32>,
    cell_objects: Vec<u32>,
    num_classes: usize,
}

impl SimWorld {
    /// Builds the scene of `world`, with object sizes by the class names of `vocabulary`.
    ///
    /// # Errors
    /// [`SimError`] for an empty grid or a bad resolution, an occupancy of the wrong length, a
    /// class id outside the vocabulary, a non-finite position or height, more classes than
    /// `u16` ids, or a grid with no free cell.
    ///
    /// # Complexity
    /// O(cells + objects · cells per footprint).
    pub fn new(world: &World, vocabulary: &Vocabulary) -> Result<SimWorld, SimError> {
        let (w, h, res) = (world.width, world.height, world.resolution_m);
        if w == 0 || h == 0 || w.checked_mul(h).is_none() || !(res > 0.0 && res.is_finite()) {
            return Err(SimError::InvalidGrid {
                width: w,
                height: h,
                resolution_m: res,
            });
        }
        let cells = w * h;
        if world.occupied.len() != cells {
            return Err(SimError::OccupancyLength {
                expected: cells,
                actual: world.occupied.len(),
            });
        }
        let num_classes = vocabulary.classes.len();
        if num_classes >= usize::from(NO_CLASS) {
            return Err(SimError::TooManyClasses { num_classes });
        }
        if !world.occupied.iter().any(|&o| !o) {
            return Err(SimError::NoFreeCell);
        }
        let mut block_height_m: Vec<f64> = world
            .occupied
            .iter()
            .map(|&o| if o { WALL_HEIGHT_M } else { 0.0 })
            .collect();
        let mut furniture_class = vec![NO_CLASS; cells];
        for (index, f) in world.furniture.iter().enumerate() {
            if f.class >= num_classes {
                return Err(SimError::UnknownFurnitureClass {
                    furniture: index,
                    class: f.class,
                    num_classes,
                });
            }
            if !f.height_m.is_finite() {
                return Err(SimError::NonFinite {
                    what: "furniture",
                    index,
                });
            }
            let [c0, r0, c1, r1] = f.cells;
            for row in r0..r1.min(h) {
                for col in c0..c1.min(w) {
                    let s = row * w + col;
                    if world.occupied[s] {
                        block_height_m[s] = f.height_m.max(0.0);
                        furniture_class[s] = f.class as u16;
                    }
                }
            }
        }
        let mut objects = Vec::with_capacity(world.objects.len());
        for (index, o) in world.objects.iter().enumerate() {
            if o.class >= num_classes {
                return Err(SimError::UnknownClass {
                    object: index,
                    class: o.class,
                    num_classes,
                });
            }
            if !o.position.iter().all(|p| p.is_finite()) {
                return Err(SimError::NonFinite {
                    what: "object",
                    index,
                });
            }
            objects.push(SimObject {
                class: o.class as u16,
                position: o.position,
                size_m: object_size_m(&vocabulary.classes[o.class].name),
            });
        }
        let (cell_start, cell_objects) = index_objects(w, h, res, &objects);
        Ok(SimWorld {
            width: w,
            height: h,
            resolution_m: res,
            occupied: world.occupied.clone(),
            block_height_m,
            block_label: vec![NO_CLASS; cells],
            furniture_class,
            furniture: world.furniture.clone(),
            objects,
            cell_start,
            cell_objects,
            num_classes,
        })
    }

    /// Generates a household world ([`World::generate`] with [`Vocabulary::household`]) of
    /// `width × height` cells of `resolution_m` and builds its scene.
    ///
    /// # Errors
    /// [`SimError::World`] if the generator refuses the size (fewer than 16 × 16 cells, or a
    /// resolution that is not positive).
    pub fn household(
        seed: u64,
        width: usize,
        height: usize,
        resolution_m: f64,
    ) -> Result<SimWorld, SimError> {
        let vocabulary = Vocabulary::household();
        let spec = WorldSpec {
            width,
            height,
            resolution_m,
            complete_concepts: false,
            drop_probability: 0.0,
        };
        let world = World::generate(&vocabulary, &spec, seed)?;
        SimWorld::new(&world, &vocabulary)
    }

    /// Labels furniture pixels with the furniture's class (`true`), or with
    /// [`NO_CLASS`] like walls (`false`, the default). The anchor object of each piece of
    /// furniture (a table's "table") sits inside the furniture's block and is never seen, so
    /// with the default a labeller never reports the anchor classes.
    pub fn with_furniture_labels(mut self, on: bool) -> SimWorld {
        self.block_label = if on {
            self.furniture_class.clone()
        } else {
            vec![NO_CLASS; self.furniture_class.len()]
        };
        self
    }

    /// Map width (cells).
    pub fn width(&self) -> usize {
        self.width
    }

    /// Map height (cells).
    pub fn height(&self) -> usize {
        self.height
    }

    /// Cell side (m).
    pub fn resolution_m(&self) -> f64 {
        self.resolution_m
    }

    /// Classes of the vocabulary: the labeller's class ids are `0..num_classes()`.
    pub fn num_classes(&self) -> usize {
        self.num_classes
    }

    /// Ground truth: the occupancy, row-major (`true` = occupied).
    pub fn occupancy(&self) -> &[bool] {
        &self.occupied
    }

    /// Ground truth: the objects, in the world's order.
    pub fn objects(&self) -> &[SimObject] {
        &self.objects
    }

    /// Ground truth: the furniture (occupied blocks that are not walls), in the world's order.
    pub fn furniture(&self) -> &[Furniture] {
        &self.furniture
    }

    /// Height (m) of the block standing in cell `s`: [`WALL_HEIGHT_M`] for a wall, the
    /// furniture's height for furniture, 0 for a free cell or an `s` off the map.
    pub fn block_height_m(&self, s: usize) -> f64 {
        self.block_height_m.get(s).copied().unwrap_or(0.0)
    }

    /// Centre (m) of cell `s`: ((col + 0.5) · res, (row + 0.5) · res).
    pub fn cell_centre(&self, s: usize) -> [f64; 2] {
        let (row, col) = (s / self.width, s % self.width);
        [
            (col as f64 + 0.5) * self.resolution_m,
            (row as f64 + 0.5) * self.resolution_m,
        ]
    }

    /// The cell (`row · width + col`) the pose stands in; a pose off the map (or NaN) maps to
    /// the nearest cell on the map.
    pub fn cell_of(&self, pose: &Pose) -> usize {
        let clamp = |v: f64, n: usize| {
            let i = (v / self.resolution_m).floor();
            if i >= 0.0 { (i as usize).min(n - 1) } else { 0 }
        };
        clamp(pose.y_m, self.height) * self.width + clamp(pose.x_m, self.width)
    }

    /// The yaw (rad) of the robot after attempting `action` (see the table in the module
    /// documentation).
    pub fn yaw_of(action: Action) -> f64 {
        use std::f64::consts::{FRAC_PI_2, PI};
        match action {
            Action::Forward => -FRAC_PI_2,
            Action::Backward => FRAC_PI_2,
            Action::Left => PI,
            Action::Right => 0.0,
        }
    }

    /// A starting pose, deterministic per seed: the centre of a free cell drawn uniformly
    /// (ChaCha8 seeded with `seed`) from the free cells whose 5 × 5 neighbourhood is free (if
    /// there are none, whose 3 × 3 neighbourhood is, and if none, any free cell), facing one
    /// of the four grid directions drawn from the same stream.
    pub fn start_pose(&self, seed: u64) -> Pose {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let candidates = [2, 1, 0]
            .iter()
            .map(|&radius| self.cells_with_clearance(radius))
            .find(|c| !c.is_empty())
            .expect("SimWorld::new checked that a free cell exists");
        let s = candidates[rng.random_range(0..candidates.len())];
        let [x_m, y_m] = self.cell_centre(s);
        let action = Action::ALL[rng.random_range(0..Action::ALL.len())];
        Pose {
            x_m,
            y_m,
            yaw_rad: SimWorld::yaw_of(action),
        }
    }

    /// Free cells whose (2 · radius + 1)² neighbourhood lies on the map and is free.
    fn cells_with_clearance(&self, radius: usize) -> Vec<usize> {
        let (w, h) = (self.width, self.height);
        (0..w * h)
            .filter(|&s| {
                let (row, col) = (s / w, s % w);
                row >= radius
                    && col >= radius
                    && row + radius < h
                    && col + radius < w
                    && (row - radius..=row + radius)
                        .all(|r| (col - radius..=col + radius).all(|c| !self.occupied[r * w + c]))
            })
            .collect()
    }

    /// The grid MDP of the world's occupancy with this slip (and an unused discount 0.5): the
    /// motion model of [`SimWorld::step`]. Build it once to step a large map many times with
    /// [`SimWorld::step_with`].
    ///
    /// # Errors
    /// [`MdpError::InvalidSlip`] if `slip` is not in [0, 1].
    pub fn motion_model(&self, slip: f64) -> Result<GridMdp, MdpError> {
        GridMdp::new(self.width, self.height, self.occupied.clone(), 0.5, slip)
    }

    /// Moves the robot one cell: the grid MDP's motion model ([`GridMdp::sample_step`] with
    /// uniform sample `u ∈ [0, 1)`: the intended move with probability 1 − slip, each
    /// perpendicular move with slip / 2, a move into an occupied cell or off the map stays).
    /// The robot ends at the centre of the cell reached, facing the direction of the
    /// commanded `action` ([`SimWorld::yaw_of`]), also when the move slipped or was blocked.
    ///
    /// # Errors
    /// [`MdpError::InvalidSlip`] if `slip` is not in [0, 1].
    ///
    /// # Complexity
    /// O(cells): it builds the motion model ([`SimWorld::motion_model`]) each call.
    pub fn step(&self, pose: &Pose, action: Action, slip: f64, u: f64) -> Result<Pose, MdpError> {
        Ok(self.step_with(&self.motion_model(slip)?, pose, action, u))
    }

    /// [`SimWorld::step`] with a motion model built once by [`SimWorld::motion_model`]. O(1).
    pub fn step_with(&self, mdp: &GridMdp, pose: &Pose, action: Action, u: f64) -> Pose {
        let s = mdp.sample_step(self.cell_of(pose), action, u);
        let [x_m, y_m] = self.cell_centre(s);
        Pose {
            x_m,
            y_m,
            yaw_rad: SimWorld::yaw_of(action),
        }
    }

    /// The pose as the [`RobotPose`] payload, with the camera height and the step count.
    pub fn robot_pose(&self, pose: &Pose, camera_height_m: f64, step: u32) -> RobotPose {
        RobotPose {
            x_m: pose.x_m,
            y_m: pose.y_m,
            yaw_rad: pose.yaw_rad,
            camera_height_m,
            cell: self.cell_of(pose) as u32,
            step,
        }
    }

    /// The objects whose footprint overlaps cell `s`.
    fn objects_in(&self, s: usize) -> &[u32] {
        &self.cell_objects[self.cell_start[s] as usize..self.cell_start[s + 1] as usize]
    }
}

/// The per-cell object index, in compressed rows: each object is listed in every cell its
/// footprint (the cube's x–y square) overlaps.
fn index_objects(w: usize, h: usize, res: f64, objects: &[SimObject]) -> (Vec<u32>, Vec<u32>) {
    let range = |lo: f64, hi: f64, n: usize| {
        let a = (lo / res).floor().max(0.0);
        let b = (hi / res).floor().min(n as f64 - 1.0);
        (a <= b).then_some(a as usize..=b as usize)
    };
    let footprint = |o: &SimObject| {
        let (lo, hi) = (o.min(), o.max());
        Some((range(lo[0], hi[0], w)?, range(lo[1], hi[1], h)?))
    };
    let mut count = vec![0u32; w * h + 1];
    for o in objects {
        if let Some((cols, rows)) = footprint(o) {
            for row in rows {
                for col in cols.clone() {
                    count[row * w + col + 1] += 1;
                }
            }
        }
    }
    for s in 0..w * h {
        count[s + 1] += count[s];
    }
    let mut fill = count.clone();
    let mut cell_objects = vec![0u32; count[w * h] as usize];
    for (i, o) in objects.iter().enumerate() {
        if let Some((cols, rows)) = footprint(o) {
            for row in rows {
                for col in cols.clone() {
                    let s = row * w + col;
                    cell_objects[fill[s] as usize] = i as u32;
                    fill[s] += 1;
                }
            }
        }
    }
    (count, cell_objects)
}

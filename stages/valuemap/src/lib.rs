//! # The value-map stage
//!
//! For the search targets that are neither found nor declared absent (at most K), builds the
//! value maps V_i over the occupancy map's cell centres from the fused detections (planar
//! metric, eq. 3.5), the costmaps from the exact distance transform of the map, and the basis
//! φ = [V_1..V_K, E, 1 − C_1..1 − C_H] normalised onto [−R_min, 1] (method.md §3).
//!
//! With the belief (`belief = true`, method.md §6) each depth frame is a look: the free cells
//! it saw ([`sarex_core::search::visibility`]) lower every undetected target's belief by the
//! detector's miss probability, the normalised posterior takes V_i's place in the basis, and a
//! target whose probability of being in the house falls below the threshold is declared
//! absent ([`sarex_core::search::belief`]). E, the exploration function (`explore = true`),
//! is 1 on the free cells not looked at yet. `belief = false` keeps the seed's static V_i.
//!
//! With a depth input it also estimates each target's position over the sensor's field of
//! view (a fixed grid of depth pixels back-projected to 3-D, "3d" metric, the arg-max of
//! eq. 3.6).

pub mod kind;

use std::collections::VecDeque;
use std::time::Duration;

use sarex_core::costmap::{self, Basis};
use sarex_core::search::belief::{self, Absence, BeliefParams, Looks, MissProducts};
use sarex_core::search::detector::DetectorModel;
use sarex_core::search::visibility::{self, CameraView, GridGeometry, ViewModel, VisibleSets};
use sarex_core::semantics::SemanticModel;
use sarex_core::spatial::{self, Detection as SpatialDetection, GridSpec, Metric, TermCache};
use sarex_ipc_types::{
    BasisMaps, CELL_FREE, CELL_OCCUPIED, DepthFrame, MAX_COSTMAPS, MAX_EXPLORE, MAX_TARGETS, OccupancyMap,
    SemanticState, TargetEstimate, validate_capacity,
};
use sarex_stage_runtime::{Flow, Received, Runtime, RuntimeError, StageConfig};
use serde::Deserialize;

/// The stage's parameters.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// The semantic model file (its spatial relations), relative to the pipeline file.
    pub model: String,
    /// Floor (m) on every relation's standard deviation.
    pub sigma_min: f64,
    /// Lower end of the basis range [−R_min, 1].
    pub r_min: f64,
    /// Costmap radii (m), one clearance basis function each (at most 3).
    pub radii_m: Vec<f64>,
    /// Most value maps K (at most 4).
    pub targets: usize,
    /// Field-of-view sampling: every `fov_stride`-th depth pixel in both directions.
    pub fov_stride: u32,
    /// Search with negative evidence (method.md §6): the posterior replaces V_i, and targets
    /// can be declared absent. `false`: the seed's static value maps.
    pub belief: bool,
    /// Add the exploration function (1 on free cells not looked at yet) to the basis.
    pub explore: bool,
    /// π: prior probability that a target is in the house.
    pub prior_in_house: f64,
    /// ε: share of the prior spread uniformly over the free cells.
    pub uniform_share: f64,
    /// Declare a target absent below this probability.
    pub absent_below: f64,
    /// What the threshold applies to: `posterior` (P(in house | not seen)) or `mass`.
    pub absence: Absence,
    /// Also declare a target absent once every free cell has been looked at.
    pub absent_when_covered: bool,
    /// Floor on a cell's miss product (the looks are not independent).
    pub miss_floor: f64,
    /// Probability that the detector reports a target standing in a cell the camera saw.
    pub p_detect: f64,
    /// The same for a cell nearer than `view_near_m`.
    pub p_near: f64,
    /// The most it is on an obstacle's top (a table's, seen across `view_surface_m`).
    pub p_surface: f64,
    /// Range (m) below which a target may be under the image's lower edge.
    pub view_near_m: f64,
    /// Cells farther than this (m) do not count as seen.
    pub view_far_m: f64,
    /// How far (m) a look that reaches an obstacle sees across its top (objects on a table):
    /// the belief then spans the occupied cells too. 0: free cells only.
    pub view_surface_m: f64,
    /// Every `view_stride`-th image column is a ray of the look.
    pub view_stride: u32,
    /// The detection model file (per class p_d by range, on the floor and on a surface;
    /// [`DetectorModel`]), relative to the pipeline file. Without it: `p_near`, `p_detect`
    /// and `p_surface` for every class. Needs `look_sectors` ≥ 1.
    pub detector: Option<String>,
    /// Sides a cell can be seen from (each of two range bands, nearer or farther than the
    /// middle of `view_near_m`..`view_far_m`): the looks at a cell from one side and band count
    /// once, with their best detection probability ([`Looks::with_bins`]). 0: every look
    /// counts as independent.
    pub look_sectors: u32,
    /// With the belief: each target's basis function is the belief mass a look from the cell
    /// could see, and the exploration function the unlooked cells it could see
    /// ([`visibility::VisibleSets`] over the look's near..far range), rather than the belief
    /// and the unlooked cells at the cell itself.
    pub view_value: bool,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            model: "models/household.json".into(),
            sigma_min: spatial::DEFAULT_SIGMA_MIN,
            r_min: costmap::DEFAULT_R_MIN,
            radii_m: costmap::DEFAULT_RADII_M.to_vec(),
            targets: 2,
            fov_stride: 8,
            belief: true,
            explore: true,
            prior_in_house: BeliefParams::default().prior_in_house,
            uniform_share: BeliefParams::default().uniform_share,
            absent_below: BeliefParams::default().absent_below,
            absence: Absence::default(),
            absent_when_covered: BeliefParams::default().absent_when_covered,
            miss_floor: BeliefParams::default().miss_floor,
            p_detect: ViewModel::default().p_detect,
            p_near: ViewModel::default().p_near,
            p_surface: ViewModel::default().p_surface,
            view_near_m: ViewModel::default().near_m,
            view_far_m: ViewModel::default().far_m,
            view_surface_m: ViewModel::default().surface_m,
            view_stride: 2,
            detector: None,
            look_sectors: 8,
            view_value: true,
        }
    }
}

impl Params {
    /// The belief's parameters.
    pub fn belief_params(&self) -> BeliefParams {
        BeliefParams {
            prior_in_house: self.prior_in_house,
            uniform_share: self.uniform_share,
            absent_below: self.absent_below,
            absence: self.absence,
            absent_when_covered: self.absent_when_covered,
            miss_floor: self.miss_floor,
        }
    }

    /// The rule across the parameters (the kind's `together`): a detection model file needs
    /// `look_sectors` ≥ 1, the looks keeping their ranges per side. `Err((key, message))`.
    pub fn check_together(&self) -> Result<(), (&'static str, String)> {
        if self.detector.is_some() && self.look_sectors == 0 {
            return Err((
                "look_sectors",
                "a detection model file (`detector`) needs look_sectors ≥ 1 (the looks keep their ranges per side)".into(),
            ));
        }
        Ok(())
    }

    /// Direction bins per cell of the looks: `look_sectors` sides times two range bands.
    pub fn look_bins(&self) -> usize {
        self.look_sectors as usize * 2
    }

    /// The flat detection model of `p_near`, `p_detect` and `p_surface`.
    pub fn flat_detector(&self) -> DetectorModel {
        DetectorModel::flat(
            self.view_near_m,
            self.view_far_m,
            self.p_near,
            self.p_detect,
            self.p_surface,
        )
    }

    /// The look's parameters.
    pub fn view_model(&self) -> ViewModel {
        ViewModel {
            near_m: self.view_near_m,
            far_m: self.view_far_m,
            p_detect: self.p_detect,
            p_near: self.p_near,
            p_surface: self.p_surface,
            surface_m: self.view_surface_m,
            ..ViewModel::default()
        }
    }
}

/// Relations are evaluated within μ ± 8σ of each detection (see
/// [`SpatialModel::value_grid_support`](sarex_core::spatial::SpatialModel::value_grid_support)):
/// what lies beyond is below 1.3·10⁻¹⁴ of the term's peak, invisible in the `f32` basis.
pub const TAIL_SIGMAS: f64 = 8.0;

/// The fused detections of a semantic state, as the spatial model's detections.
pub fn detections(state: &SemanticState) -> Vec<SpatialDetection> {
    (0..usize::from(state.num_classes))
        .filter(|&i| state.confidence[i] > 0.0)
        .map(|i| SpatialDetection {
            class: i,
            position: state.position_m[i].map(f64::from),
            confidence: f64::from(state.confidence[i]).min(1.0),
        })
        .collect()
}

/// The targets still to be found and not declared `absent`, in the state's order, at most `k`.
pub fn open_targets(state: &SemanticState, absent: &[usize], k: usize) -> Vec<usize> {
    state
        .target_ids()
        .iter()
        .zip(&state.found_frame)
        .filter(|(t, f)| **f == u64::MAX && !absent.contains(&usize::from(**t)))
        .map(|(&t, _)| usize::from(t))
        .take(k)
        .collect()
}

/// What the value maps are a function of: the open targets, the fused detections (bit for
/// bit) and the map's cells.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BasisKey {
    targets: Vec<usize>,
    detections: Vec<(usize, [u64; 3], u64)>,
    map: MapKey,
}

impl BasisKey {
    /// The key of the value maps of `targets` for `state` over the map whose key is `map`
    /// ([`map_key`]).
    pub fn new(state: &SemanticState, map: MapKey, targets: &[usize]) -> BasisKey {
        BasisKey {
            targets: targets.to_vec(),
            detections: detections(state)
                .iter()
                .map(|d| (d.class, d.position.map(f64::to_bits), d.confidence.to_bits()))
                .collect(),
            map,
        }
    }
}

/// The part of the basis that depends on the map alone: the free cells and the normalised
/// clearances. The simulator's map is static, so this is built once per map.
#[derive(Debug, Clone)]
pub struct MapBasis {
    key: MapKey,
    free: Vec<bool>,
    /// Where a target can be: the free cells, and with `view_surface_m` > 0 the occupied
    /// ones too (a table's top, where a look across it sees).
    support: Vec<bool>,
    /// The normalised clearances, one row per radius, as the payload holds them (f32): copied
    /// into every frame's basis as they are.
    clearances: Vec<Vec<f32>>,
}

impl MapBasis {
    /// The distance transform and clearances of `map`.
    pub fn new(map: &OccupancyMap, params: &Params) -> Result<MapBasis, RuntimeError> {
        let (w, h) = (map.width as usize, map.height as usize);
        let occupied: Vec<bool> = map.cells[..w * h].iter().map(|&c| c != CELL_FREE).collect();
        let free: Vec<bool> = occupied.iter().map(|o| !o).collect();
        let support: Vec<bool> = map.cells[..w * h]
            .iter()
            .map(|&c| c == CELL_FREE || (params.view_surface_m > 0.0 && c == CELL_OCCUPIED))
            .collect();
        let stage = |e: &dyn std::fmt::Display| RuntimeError::Stage(e.to_string());
        let distance = costmap::distance_transform(w, h, &occupied, f64::from(map.resolution_m))
            .map_err(|e| stage(&e))?;
        let clearances = Basis::build(w, h, Vec::new(), &distance, &params.radii_m, &free, params.r_min)
            .map_err(|e| stage(&e))?
            .features
            .iter()
            .map(|row| row.iter().map(|&v| v as f32).collect())
            .collect();
        Ok(MapBasis {
            key: map_key(map),
            free,
            support,
            clearances,
        })
    }
}

/// The key of a map: its size, resolution and a checksum of its cells.
pub type MapKey = (u32, u32, u32, u64);

/// Size, resolution and a checksum of the cells: FNV-1a's xor and multiply over eight cells
/// at a time in four independent lanes, then the lanes and the tail one cell at a time. Any
/// single changed cell changes it (xor and multiplying by an odd number are both one-to-one),
/// and it runs at memory speed: a byte at a time, one multiply waiting on the last, it was
/// about 10 % of the value map's time at 512², each of the three times a frame computed it
/// (perf).
pub fn map_key(map: &OccupancyMap) -> MapKey {
    const PRIME: u64 = 0x100_0000_01b3;
    let cells = &map.cells[..(map.width as usize * map.height as usize).min(map.cells.len())];
    let mut lanes = [0xcbf2_9ce4_8422_2325_u64; 4];
    let blocks = cells.chunks_exact(32);
    let tail = blocks.remainder();
    for block in blocks {
        for (lane, word) in lanes.iter_mut().zip(block.chunks_exact(8)) {
            let word = u64::from_le_bytes(word.try_into().unwrap_or([0; 8]));
            *lane = (*lane ^ word).wrapping_mul(PRIME);
        }
    }
    let mixed = lanes.iter().fold(0xcbf2_9ce4_8422_2325_u64, |h, &lane| {
        (h ^ lane).wrapping_mul(PRIME)
    });
    let checksum = tail
        .iter()
        .fold(mixed, |h, &c| (h ^ u64::from(c)).wrapping_mul(PRIME));
    (map.width, map.height, map.resolution_m.to_bits(), checksum)
}

/// Rays of a [`VisibleSets`]: every 2.5°, which at the default far range of 2.5 m leaves no
/// 0.125 m cell between two rays unvisited.
pub const VISIBLE_SET_RAYS: usize = 144;

/// The map's geometry as [`visibility`] takes it.
pub fn grid_geometry(map: &OccupancyMap) -> GridGeometry {
    GridGeometry {
        width: map.width as usize,
        height: map.height as usize,
        resolution_m: f64::from(map.resolution_m),
        origin_m: [f64::from(map.origin_x_m), f64::from(map.origin_y_m)],
    }
}

/// The camera of a depth frame.
pub fn camera_view(depth: &DepthFrame) -> CameraView {
    let k = depth.intrinsics;
    CameraView {
        width: k.width as usize,
        height: k.height as usize,
        fx: f64::from(k.fx),
        fy: f64::from(k.fy),
        cx: f64::from(k.cx),
        cy: f64::from(k.cy),
        x_m: depth.pose.x_m,
        y_m: depth.pose.y_m,
        yaw_rad: depth.pose.yaw_rad,
        height_m: depth.pose.camera_height_m,
    }
}

/// A target declared absent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Declared {
    /// Class id.
    pub class: usize,
    /// Frame of the state at which it was declared.
    pub frame: u64,
    /// P(in house | not detected so far) then.
    pub in_house: f64,
}

/// The stage's algorithm without IPC: the looks so far, the targets declared absent, and the
/// basis of each state.
#[derive(Debug, Clone)]
pub struct ValueMapper {
    model: SemanticModel,
    params: Params,
    belief: BeliefParams,
    view: ViewModel,
    detector: DetectorModel,
    map_basis: Option<MapBasis>,
    looks: Option<Looks>,
    /// Per target class, its miss products over `looks`, kept up to date frame by frame.
    misses: Vec<(usize, MissProducts)>,
    /// Frame of the newest depth frame looked through.
    last_look: Option<u64>,
    absent: Vec<Declared>,
    /// The value maps V_i of the open targets and what they are a function of.
    values: Option<(BasisKey, Vec<Vec<f64>>)>,
    /// Each detection's term of the value maps, for the next rebuild.
    terms: TermCache,
    in_house: Vec<(usize, f64)>,
    rebuilt: u64,
    /// What a look from each cell could see, for `view_value` (built per map).
    visible: Option<VisibleSets>,
}

impl ValueMapper {
    /// A mapper with `detector` as the detection model; errors if a parameter is out of range.
    pub fn new(
        model: SemanticModel,
        params: Params,
        detector: DetectorModel,
    ) -> Result<ValueMapper, RuntimeError> {
        let belief = params.belief_params();
        belief
            .validate()
            .map_err(|e| RuntimeError::Stage(e.to_string()))?;
        detector
            .validate()
            .map_err(|e| RuntimeError::Stage(format!("detection model: {e}")))?;
        params
            .check_together()
            .map_err(|(key, e)| RuntimeError::Stage(format!("`{key}`: {e}")))?;
        validate_capacity("value maps", params.targets, MAX_TARGETS)?;
        Ok(ValueMapper {
            model,
            view: params.view_model(),
            detector,
            belief,
            params,
            map_basis: None,
            looks: None,
            misses: Vec::new(),
            last_look: None,
            absent: Vec::new(),
            values: None,
            terms: TermCache::new(),
            in_house: Vec::new(),
            rebuilt: 0,
            visible: None,
        })
    }

    /// The model.
    pub fn model(&self) -> &SemanticModel {
        &self.model
    }

    /// The parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The targets declared absent so far.
    pub fn absent(&self) -> &[Declared] {
        &self.absent
    }

    /// The looks so far (none before the first map).
    pub fn looks(&self) -> Option<&Looks> {
        self.looks.as_ref()
    }

    /// The newest depth frame looked through.
    pub fn last_look(&self) -> Option<u64> {
        self.last_look
    }

    /// Makes the map's part of the basis (and the looks and visible sets sized for it) unless
    /// it is there; the map's key. [`ValueMapper::look`] and [`ValueMapper::basis`] call it;
    /// the stage also calls it as a new map arrives, which a realtime sensor sends ahead of
    /// its first frame (`sarex_sensor_bridge::bridge::MAP_LEAD`).
    pub fn prepare_map(&mut self, map: &OccupancyMap) -> Result<MapKey, RuntimeError> {
        let key = map_key(map);
        if self.map_basis.as_ref().is_none_or(|m| m.key != key) {
            let cells = (map.width * map.height) as usize;
            if self.looks.as_ref().is_none_or(|l| l.cells() != cells) {
                self.looks = Some(Looks::with_bins(cells, self.params.look_bins()));
                self.misses.clear();
            }
            let map_basis = MapBasis::new(map, &self.params)?;
            if self.params.belief && self.params.view_value {
                self.visible = Some(VisibleSets::new(
                    &grid_geometry(map),
                    &map_basis.free,
                    0.0,
                    self.view.far_m,
                    self.view.surface_m,
                    VISIBLE_SET_RAYS,
                ));
            }
            self.map_basis = Some(map_basis);
        }
        Ok(key)
    }

    /// One look: the free cells `depth` saw count against every target not yet detected.
    /// A frame is looked through once; older frames than the newest looked through are
    /// ignored.
    pub fn look(&mut self, depth: &DepthFrame, frame: u64, map: &OccupancyMap) -> Result<(), RuntimeError> {
        if self.last_look.is_some_and(|f| f >= frame) {
            return Ok(());
        }
        self.last_look = Some(frame);
        if !self.params.belief && !self.params.explore {
            return Ok(());
        }
        self.prepare_map(map)?;
        let (Some(map_basis), Some(looks)) = (self.map_basis.as_ref(), self.looks.as_mut()) else {
            return Ok(());
        };
        let camera = camera_view(depth);
        let rays = visibility::column_rays(
            &camera,
            &depth.depth_mm,
            self.params.view_stride as usize,
            self.view.floor_m,
        );
        let seen = visibility::seen_cells(
            &grid_geometry(map),
            &map_basis.free,
            [camera.x_m, camera.y_m],
            &rays,
            &self.view,
        );
        let free = &map_basis.free;
        let detector = &self.detector;
        let coded = seen
            .into_iter()
            .filter_map(|(s, t)| Some((s, detector.range_code(t, !free[s])?, t)));
        let sectors = self.params.look_sectors as usize;
        if sectors == 0 {
            // Every look counts, with the default row's probability.
            let p = detector.codes("");
            looks.observe(coded.map(|(s, code, _)| (s, p[code])));
            return Ok(());
        }
        let grid = grid_geometry(map);
        let band_m = (self.view.near_m + self.view.far_m) / 2.0;
        looks.observe_from(coded.map(|(s, code, t)| {
            // The side the cell is seen from, and whether from near or far.
            let c = grid.centre(s);
            let bearing = (camera.y_m - c[1]).atan2(camera.x_m - c[0]);
            let turn = (bearing / std::f64::consts::TAU).rem_euclid(1.0);
            let sector = ((turn * sectors as f64) as usize).min(sectors - 1);
            (s, code, sector + sectors * usize::from(t >= band_m))
        }));
        Ok(())
    }

    /// The basis for `state` (of frame `frame`) over `map`, into `out`: declares absent the
    /// open targets whose probability of being in the house fell below the threshold, then
    /// writes the remaining open targets' maps, the exploration function and the clearances.
    /// Returns the value maps' targets.
    pub fn basis(
        &mut self,
        frame: u64,
        state: &SemanticState,
        map: &OccupancyMap,
        out: &mut BasisMaps,
    ) -> Result<Vec<usize>, RuntimeError> {
        let map_key = self.prepare_map(map)?;
        let mut targets = self.open(state);
        self.update_value_maps(state, map, map_key, &targets)?;
        // (the cached maps, borrowed: with the belief only read, without it copied once)
        let cached = self.values.as_ref().map_or(&[][..], |(_, maps)| maps.as_slice());
        let maps: Vec<Vec<f64>>;
        let mut in_house = vec![1.0; targets.len()];
        if self.params.belief {
            let (Some(map_basis), Some(looks)) = (self.map_basis.as_ref(), self.looks.as_ref()) else {
                return Err(RuntimeError::Stage("no map".into()));
            };
            let mut kept = (Vec::new(), Vec::new(), Vec::new());
            for (&t, values) in targets.iter().zip(cached) {
                let p = self.detector.codes(&self.model.objects[t]);
                let miss = match self.misses.iter().position(|(class, _)| *class == t) {
                    Some(i) => {
                        looks.update_misses(&mut self.misses[i].1, &p);
                        &self.misses[i].1
                    }
                    None => {
                        self.misses.push((t, looks.misses(&p)));
                        &self.misses[self.misses.len() - 1].1
                    }
                };
                let posterior = belief::posterior_given(
                    values,
                    &map_basis.support,
                    miss.values(),
                    looks.looked(),
                    &self.belief,
                )
                .map_err(|e| RuntimeError::Stage(e.to_string()))?;
                if posterior.is_absent(&self.belief) {
                    self.absent.push(Declared {
                        class: t,
                        frame,
                        in_house: posterior.in_house(),
                    });
                } else {
                    kept.0.push(t);
                    kept.1.push(posterior.belief());
                    kept.2.push(posterior.in_house());
                }
            }
            (targets, maps, in_house) = kept;
        } else {
            maps = cached.to_vec();
        }
        self.in_house = targets.iter().copied().zip(in_house.iter().copied()).collect();
        let done = state.targets_len > 0 && self.open(state).is_empty();
        let Some(map_basis) = self.map_basis.as_ref() else {
            return Err(RuntimeError::Stage("no map".into()));
        };
        let mut named: Vec<(String, Vec<f64>)> = targets
            .iter()
            .zip(maps)
            .map(|(&t, v)| (self.model.objects[t].clone(), v))
            .collect();
        let explore = self.params.explore && self.looks.is_some();
        if let (true, Some(looks)) = (explore, self.looks.as_ref()) {
            let unlooked = map_basis
                .free
                .iter()
                .zip(looks.looked())
                .map(|(&f, &l)| if f && !l { 1.0 } else { 0.0 })
                .collect();
            named.push(("explore".to_owned(), unlooked));
        }
        // With the belief, the maps become what a look from each cell could see of them (one
        // pass over the visible sets for all of them).
        if self.params.belief {
            let raw: Vec<&[f64]> = named.iter().map(|(_, v)| v.as_slice()).collect();
            if let Some(viewed) = self.viewed(&raw) {
                for ((_, v), seen) in named.iter_mut().zip(viewed) {
                    *v = seen;
                }
            }
        }
        fill_basis(
            out,
            &named,
            &targets,
            usize::from(explore),
            map_basis,
            self.params.r_min,
            map,
            done,
        )?;
        for (k, &(_, p)) in self.in_house.iter().enumerate() {
            out.in_house[k] = p as f32;
        }
        let cells = (map.width * map.height) as usize;
        match self.looks.as_ref() {
            Some(looks) => {
                for (o, &l) in out.looked[..cells].iter_mut().zip(looks.looked()) {
                    *o = u8::from(l);
                }
            }
            None => out.looked[..cells].fill(0),
        }
        let absent: Vec<usize> = self.absent.iter().map(|d| d.class).collect();
        out.num_absent = absent.len().min(MAX_TARGETS) as u16;
        for (slot, &a) in out.absent.iter_mut().zip(&absent) {
            *slot = a as u16;
        }
        Ok(targets)
    }

    /// What a look from each cell could see of each of `maps`, with `view_value` (None
    /// without it).
    fn viewed(&self, maps: &[&[f64]]) -> Option<Vec<Vec<f64>>> {
        match (&self.visible, self.params.view_value) {
            (Some(sets), true) => Some(maps.iter().map(|m| sets.sum(m)).collect()),
            _ => None,
        }
    }

    /// The open targets of `state`: not found, not declared absent, at most `targets`.
    pub fn open(&self, state: &SemanticState) -> Vec<usize> {
        let absent: Vec<usize> = self.absent.iter().map(|d| d.class).collect();
        open_targets(state, &absent, self.params.targets)
    }

    /// Makes `self.values` V_i of `targets` (eq. 3.5, planar), rebuilt only when the targets,
    /// the detections or the map changed.
    fn update_value_maps(
        &mut self,
        state: &SemanticState,
        map: &OccupancyMap,
        map_key: MapKey,
        targets: &[usize],
    ) -> Result<(), RuntimeError> {
        let key = BasisKey::new(state, map_key, targets);
        if self.values.as_ref().is_some_and(|(k, _)| *k == key) {
            return Ok(());
        }
        let grid = GridSpec {
            width: map.width as usize,
            height: map.height as usize,
            resolution: f64::from(map.resolution_m),
            origin: [f64::from(map.origin_x_m), f64::from(map.origin_y_m)],
            z: 0.0,
        };
        let found = detections(state);
        let mut maps = Vec::with_capacity(targets.len());
        for &t in targets {
            let values = self
                .model
                .spatial
                .value_grid_support_cached(
                    t,
                    &grid,
                    &found,
                    Metric::Planar,
                    self.params.sigma_min,
                    TAIL_SIGMAS,
                    &mut self.terms,
                )
                .map_err(|e| RuntimeError::Stage(e.to_string()))?;
            maps.push(values);
        }
        self.terms.next_generation();
        self.rebuilt += 1;
        self.values = Some((key, maps));
        Ok(())
    }

    /// What the summary reports: the targets declared absent, and each open target's
    /// probability of being in the house.
    pub fn summary(&self) -> serde_json::Value {
        let names = &self.model.objects;
        serde_json::json!({
            "absent": self.absent.iter().map(|d| serde_json::json!({
                "class": names[d.class], "frame": d.frame, "in_house": d.in_house,
            })).collect::<Vec<_>>(),
            "in_house": self.in_house.iter().map(|&(t, p)| serde_json::json!({
                "class": names[t], "p": p,
            })).collect::<Vec<_>>(),
            "looked_cells": self.looks.as_ref().map_or(0, Looks::looked_count),
            "value_maps_rebuilt": self.rebuilt,
        })
    }
}

/// Writes the basis into the payload: the `functions` (K value maps, then `explore`
/// exploration functions, one value per cell) each normalised onto [−R_min, 1] over the free
/// cells (`costmap::normalise`, straight into the payload's f32 rows: the bits of
/// [`Basis::build`]'s features cast to f32), then the map's clearances (f32 rows of the
/// basis's size, [`MapBasis`]).
///
/// # Errors
/// More functions than the payload holds, a function or clearance row not of the map's size,
/// a non-finite value at a free cell (named), an invalid `r_min`.
#[allow(clippy::too_many_arguments)]
pub fn fill_basis(
    out: &mut BasisMaps,
    functions: &[(String, Vec<f64>)],
    targets: &[usize],
    explore: usize,
    map_basis: &MapBasis,
    r_min: f64,
    map: &OccupancyMap,
    done: bool,
) -> Result<(), RuntimeError> {
    let clearances = &map_basis.clearances;
    validate_capacity("value maps", targets.len(), MAX_TARGETS)?;
    validate_capacity("exploration functions", explore, MAX_EXPLORE)?;
    validate_capacity("basis functions", functions.len(), targets.len() + explore)?;
    validate_capacity("costmaps", clearances.len(), MAX_COSTMAPS)?;
    let cells = (map.width * map.height) as usize;
    out.width = map.width;
    out.height = map.height;
    out.num_values = targets.len() as u16;
    out.num_explore = explore as u16;
    out.num_costmaps = clearances.len() as u16;
    out.episode_done = u32::from(done);
    out.targets = [0; MAX_TARGETS];
    out.in_house = [1.0; MAX_TARGETS];
    out.num_absent = 0;
    for (k, &t) in targets.iter().enumerate() {
        out.targets[k] = t as u16;
    }
    for s in 0..cells {
        out.blocked[s] = u8::from(map.cells[s] != CELL_FREE);
    }
    if map_basis.free.len() != cells {
        return Err(RuntimeError::Stage(format!(
            "the map's basis has {} cells, the map {cells}",
            map_basis.free.len()
        )));
    }
    for (row, (name, function)) in out.features.iter_mut().zip(functions) {
        if function.len() != cells {
            return Err(RuntimeError::Stage(format!(
                "basis function `{name}`: {} values for a map of {cells} cells",
                function.len()
            )));
        }
        costmap::normalise_to_f32(function, &map_basis.free, r_min, &mut row[..cells])
            .map_err(|e| RuntimeError::Stage(format!("basis function `{name}`: {e}")))?;
    }
    for (row, clearance) in out.features[targets.len() + explore..].iter_mut().zip(clearances) {
        // (made for the same map; a shorter row would be a map changed without a new basis)
        validate_capacity("clearance cells", cells, clearance.len())?;
        row[..cells].copy_from_slice(&clearance[..cells]);
    }
    Ok(())
}

/// Field-of-view target estimates: each open target's arg-max of V_i over the back-projected
/// depth pixels (every `stride`-th), "3d" metric.
pub fn fov_estimates(
    model: &SemanticModel,
    params: &Params,
    state: &SemanticState,
    depth: &DepthFrame,
    targets: &[usize],
) -> Vec<TargetEstimate> {
    let k = depth.intrinsics;
    let pose = depth.pose;
    let (sin, cos) = pose.yaw_rad.sin_cos();
    let stride = params.fov_stride.max(1) as usize;
    let mut points = Vec::new();
    for v in (0..k.height as usize).step_by(stride) {
        for u in (0..k.width as usize).step_by(stride) {
            let mm = depth.depth_mm[v * k.width as usize + u];
            if mm == 0 {
                continue;
            }
            let d = f64::from(mm) / 1000.0;
            let right = (u as f64 + 0.5 - f64::from(k.cx)) / f64::from(k.fx) * d;
            let down = (v as f64 + 0.5 - f64::from(k.cy)) / f64::from(k.fy) * d;
            points.push([
                pose.x_m + d * cos + right * sin,
                pose.y_m + d * sin - right * cos,
                pose.camera_height_m - down,
            ]);
        }
    }
    let found = detections(state);
    targets
        .iter()
        .filter_map(|&t| {
            let values = model
                .spatial
                .value_map(t, &points, &found, Metric::ThreeD, params.sigma_min)
                .ok()?;
            let best = spatial::argmax(&values)?;
            Some(TargetEstimate {
                class_id: t as u16,
                _reserved: 0,
                value: values[best] as f32,
                position_m: points[best].map(|v| v as f32),
            })
        })
        .collect()
}

/// Depth frames the stage keeps: with the one being received, the subscriber's borrow limit (4).
const DEPTHS_KEPT: usize = 3;

/// Of `kept` (oldest first), the one of `frame`; else the nearest: the newest older one, or the
/// oldest when every one kept is newer (the states lag by more than the ring holds).
fn frame_or_nearest<T>(kept: &VecDeque<T>, frame_of: impl Fn(&T) -> u64, frame: u64) -> Option<&T> {
    kept.iter().rev().find(|d| frame_of(d) <= frame).or(kept.front())
}

/// The detection model `params` name (resolved against the pipeline file), or the flat one
/// of their `p_*` parameters.
pub fn load_detector(config: &StageConfig, params: &Params) -> Result<DetectorModel, RuntimeError> {
    let Some(file) = &params.detector else {
        return Ok(params.flat_detector());
    };
    let path = config.resolve(file);
    let text = std::fs::read_to_string(&path)
        .map_err(|e| RuntimeError::Stage(format!("{}: {e}", path.display())))?;
    DetectorModel::from_json(&text).map_err(|e| RuntimeError::Stage(format!("{}: {e}", path.display())))
}

/// Runs the stage: one basis per semantic state (with the latest map). Each depth frame is
/// looked through once, as it arrives; a state waits until the depth of its own frame has been
/// looked through (when there is a depth input), so a lockstep episode is the same whatever
/// the timing.
pub fn run(config: StageConfig) -> Result<(), RuntimeError> {
    let params: Params = config.params()?;
    let model = sarex_semantic_stage::load_model(&config.resolve(&params.model))?;
    let detector = load_detector(&config, &params)?;
    let mut mapper = ValueMapper::new(model, params, detector)?;
    let mut rt = Runtime::new(config)?;
    let mut state_in = kind::STATE.open(&mut rt)?;
    let mut map_in = kind::MAP.open(&mut rt)?;
    let mut depth_in = kind::DEPTH.open_optional(&mut rt)?;
    let mut basis_out = kind::BASIS.create(&mut rt)?;
    let mut targets_out = kind::TARGETS.create(&mut rt)?;
    let mut map = None;
    // The newest few depth frames: a state's field-of-view estimate uses the depth of its own
    // frame (a newer one may have arrived while the state was being made).
    let mut depths: VecDeque<Received<DepthFrame>> = VecDeque::new();
    let mut pending = None;
    rt.run(Duration::from_millis(100), |rt| {
        if let Some(m) = map_in.latest(rt)? {
            mapper.prepare_map(m.payload())?;
            map = Some(m);
        }
        if let Some(input) = depth_in.as_mut() {
            // (the kept samples plus the one being received stay within the borrow limit)
            while let Some(d) = input.receive(rt)? {
                if let Some(m) = map.as_ref() {
                    mapper.look(d.payload(), d.header().frame, m.payload())?;
                }
                depths.push_back(d);
                if depths.len() > DEPTHS_KEPT {
                    depths.pop_front();
                }
            }
        }
        if let Some(s) = state_in.latest(rt)? {
            pending = Some(s);
        }
        let (Some(state), Some(map)) = (pending.as_ref(), map.as_ref()) else {
            return Ok(Flow::Continue);
        };
        let frame = state.header().frame;
        // Depth frames that arrived before the map are looked through now.
        for d in &depths {
            mapper.look(d.payload(), d.header().frame, map.payload())?;
        }
        if depth_in.is_some() && mapper.last_look().is_none_or(|f| f < frame) {
            return Ok(Flow::Continue); // the depth of this frame has not arrived yet
        }
        let stamp = state.stamp();
        let s = state.payload();
        // (not zeroed: `fill_basis` writes every used cell of every used row, 0.3 MB of the
        // 7.6 MB payload at 128²)
        let mut out = basis_out.loan_recycled()?;
        let targets = mapper.basis(frame, s, map.payload(), out.payload_mut())?;
        basis_out.send(rt, &stamp, out)?;
        if let serde_json::Value::Object(summary) = mapper.summary() {
            for (key, value) in summary {
                rt.set_summary(&key, value);
            }
        }
        let depth = frame_or_nearest(&depths, |d| d.header().frame, frame);
        if let Some(d) = depth {
            let estimates = fov_estimates(mapper.model(), mapper.params(), s, d.payload(), &targets);
            targets_out.publish(rt, &stamp, |out| {
                validate_capacity("target estimates", estimates.len(), MAX_TARGETS)?;
                out.count = estimates.len() as u32;
                out.items[..estimates.len()].copy_from_slice(&estimates);
                Ok(())
            })?;
        }
        pending = None;
        Ok(Flow::Continue)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_state_gets_the_depth_of_its_own_frame_else_the_nearest_kept() {
        let kept: VecDeque<u64> = [4, 5, 6].into();
        let pick = |frame| frame_or_nearest(&kept, |&f| f, frame).copied();
        assert_eq!(pick(5), Some(5), "its own frame, though 6 is newer");
        assert_eq!(pick(9), Some(6), "its own is late: the newest older");
        assert_eq!(pick(2), Some(4), "all kept are newer: the oldest");
        assert_eq!(frame_or_nearest(&VecDeque::<u64>::new(), |&f| f, 3), None);
    }

    /// Any one cell changed to any other value changes a map's key, in the lanes and in the
    /// tail (a 37 × 29 map: 1073 cells, 33 blocks of 32 and a tail of 17); the same cells give
    /// the same key, and the size and resolution count.
    #[test]
    fn any_changed_cell_changes_the_map_key() {
        let mut map = sarex_ipc_types::boxed_default::<OccupancyMap>();
        (map.width, map.height, map.resolution_m) = (37, 29, 0.125);
        for (i, c) in map.cells[..37 * 29].iter_mut().enumerate() {
            *c = if i % 7 == 0 { CELL_OCCUPIED } else { CELL_FREE };
        }
        let key = map_key(&map);
        let mut same = sarex_ipc_types::boxed_default::<OccupancyMap>();
        (same.width, same.height, same.resolution_m) = (37, 29, 0.125);
        same.cells[..37 * 29].copy_from_slice(&map.cells[..37 * 29]);
        assert_eq!(map_key(&same), key);
        for cell in 0..37 * 29 {
            let was = map.cells[cell];
            for value in [CELL_FREE, CELL_OCCUPIED, 1, 255] {
                map.cells[cell] = value;
                assert_eq!(map_key(&map) == key, value == was, "cell {cell} set to {value}");
            }
            map.cells[cell] = was;
        }
        // (cells past the map's size are not part of it)
        map.cells[37 * 29] = CELL_OCCUPIED;
        assert_eq!(map_key(&map), key);
        map.width = 29;
        map.height = 37;
        assert_ne!(map_key(&map), key);
        (map.width, map.height, map.resolution_m) = (37, 29, 0.25);
        assert_ne!(map_key(&map), key);
    }
}

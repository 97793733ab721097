//! How likely the detector reports an object that a look saw, per class, by range and by
//! whether the object stands on the floor or on an obstacle's top (method.md §6, p_d(s)).
//!
//! A flat p_d overstates what a look at a knife tells: in the simulator's 320 × 240 image a
//! knife at 1 m covers about a dozen pixels, fewer than the adapter's threshold, while a sofa
//! is found from across the room. The model is a table per class of p_d per range bin, on the
//! floor and on a surface, measured on generated households
//! (`cargo run --release -p sarex-eval --example calibrate`), with a default row for the
//! classes the table does not name.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// Most range bins of a table (a look's range code is `bin + MAX_RANGE_BINS · surface`, so
/// both fit in a 16-bit mask).
pub const MAX_RANGE_BINS: usize = 8;

/// Range codes a look can have: [`MAX_RANGE_BINS`] on the floor, as many on a surface.
pub const RANGE_CODES: usize = 2 * MAX_RANGE_BINS;

/// p_d per range bin, on the floor and on an obstacle's top.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RangeTable {
    /// On a free cell, one per range bin.
    pub floor: Vec<f64>,
    /// On an occupied cell (a table's top), one per range bin.
    pub surface: Vec<f64>,
}

/// The detection model: range bins and a table per class.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectorModel {
    /// Upper edges (m) of the range bins, increasing; a look farther than the last counts
    /// for nothing.
    pub edges_m: Vec<f64>,
    /// For the classes `classes` does not name.
    pub default: RangeTable,
    /// Per class name.
    #[serde(default)]
    pub classes: BTreeMap<String, RangeTable>,
    /// How the table was measured (free text, kept with the numbers).
    #[serde(default)]
    pub source: String,
}

/// Why a detection model is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DetectorError {
    /// The range bins are empty, too many, not increasing or not positive.
    #[error("edges_m must be 1..={MAX_RANGE_BINS} increasing positive ranges, got {0:?}")]
    Edges(Vec<f64>),
    /// A row has the wrong length or a value outside [0, 1].
    #[error("{row}: {what} must hold {bins} probabilities in [0, 1], got {values:?}")]
    Row {
        /// `default` or the class name.
        row: String,
        /// `floor` or `surface`.
        what: &'static str,
        /// Range bins.
        bins: usize,
        /// What it holds.
        values: Vec<f64>,
    },
    /// The file is not a detection model.
    #[error("{0}")]
    Parse(String),
}

impl DetectorModel {
    /// One table for every class: `p_near` below `near_m`, `p_detect` up to `far_m`, at most
    /// `p_surface` on a surface (the flat model of [`super::visibility::ViewModel`]).
    pub fn flat(near_m: f64, far_m: f64, p_near: f64, p_detect: f64, p_surface: f64) -> DetectorModel {
        let (edges_m, floor) = if near_m > 0.0 && near_m < far_m {
            (vec![near_m, far_m], vec![p_near, p_detect])
        } else {
            (vec![far_m], vec![p_detect])
        };
        let surface = floor.iter().map(|p| p.min(p_surface)).collect();
        DetectorModel {
            edges_m,
            default: RangeTable { floor, surface },
            classes: BTreeMap::new(),
            source: "flat".to_owned(),
        }
    }

    /// Reads and validates a model from JSON.
    pub fn from_json(text: &str) -> Result<DetectorModel, DetectorError> {
        let model: DetectorModel =
            serde_json::from_str(text).map_err(|e| DetectorError::Parse(e.to_string()))?;
        model.validate()?;
        Ok(model)
    }

    /// Checks the bins and every row.
    pub fn validate(&self) -> Result<(), DetectorError> {
        let e = &self.edges_m;
        let increasing = e.windows(2).all(|w| w[0] < w[1]);
        if e.is_empty()
            || e.len() > MAX_RANGE_BINS
            || !increasing
            || e[0].is_nan()
            || e[0] <= 0.0
            || !e[e.len() - 1].is_finite()
        {
            return Err(DetectorError::Edges(e.clone()));
        }
        let rows = std::iter::once(("default".to_owned(), &self.default))
            .chain(self.classes.iter().map(|(k, v)| (k.clone(), v)));
        for (row, table) in rows {
            for (what, values) in [("floor", &table.floor), ("surface", &table.surface)] {
                if values.len() != e.len() || !values.iter().all(|p| (0.0..=1.0).contains(p)) {
                    return Err(DetectorError::Row {
                        row,
                        what,
                        bins: e.len(),
                        values: values.clone(),
                    });
                }
            }
        }
        Ok(())
    }

    /// The farthest range a look counts at (m).
    pub fn far_m(&self) -> f64 {
        self.edges_m.last().copied().unwrap_or(0.0)
    }

    /// The range code of a look at `range_m` (m) of a cell on a surface or not; None beyond
    /// the last edge.
    pub fn range_code(&self, range_m: f64, surface: bool) -> Option<usize> {
        let bin = self.edges_m.iter().position(|&edge| range_m <= edge)?;
        Some(bin + MAX_RANGE_BINS * usize::from(surface))
    }

    /// p_d of `class` per range code (0 for codes past the bins).
    pub fn codes(&self, class: &str) -> [f64; RANGE_CODES] {
        let table = self.classes.get(class).unwrap_or(&self.default);
        let mut p = [0.0; RANGE_CODES];
        for (b, (&floor, &surface)) in table
            .floor
            .iter()
            .zip(&table.surface)
            .enumerate()
            .take(MAX_RANGE_BINS)
        {
            p[b] = floor;
            p[b + MAX_RANGE_BINS] = surface;
        }
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_codes_follow_the_edges_and_classes_fall_back_to_the_default() {
        let mut model = DetectorModel::flat(0.5, 2.5, 0.6, 0.9, 0.75);
        model.classes.insert(
            "knife".into(),
            RangeTable {
                floor: vec![0.3, 0.2],
                surface: vec![0.25, 0.1],
            },
        );
        model.validate().unwrap();
        assert_eq!(model.range_code(0.2, false), Some(0));
        assert_eq!(model.range_code(0.5, false), Some(0));
        assert_eq!(model.range_code(0.51, true), Some(1 + MAX_RANGE_BINS));
        assert_eq!(model.range_code(2.6, false), None);
        let sofa = model.codes("sofa");
        assert_eq!((sofa[0], sofa[1], sofa[MAX_RANGE_BINS + 1]), (0.6, 0.9, 0.75));
        let knife = model.codes("knife");
        assert_eq!((knife[1], knife[MAX_RANGE_BINS]), (0.2, 0.25));
        assert_eq!(knife[2], 0.0);
        // Round trip, and bad rows refused with their name.
        let back = DetectorModel::from_json(&serde_json::to_string(&model).unwrap()).unwrap();
        assert_eq!(back, model);
        model.classes.get_mut("knife").unwrap().floor = vec![0.3];
        assert!(matches!(model.validate(), Err(DetectorError::Row { row, .. }) if row == "knife"));
        let bad = DetectorModel {
            edges_m: vec![1.0, 0.5],
            ..DetectorModel::flat(0.5, 2.5, 0.6, 0.9, 0.75)
        };
        assert!(matches!(bad.validate(), Err(DetectorError::Edges(_))));
    }
}

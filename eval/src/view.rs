//! What the picture of one episode shows ([`EpisodeView`]), independent of where the episode
//! came from: an in-process episode ([`EpisodeView::from_episode`]) or a recording
//! ([`crate::recorded`]). [`crate::plot::episode_view`] draws it.

use crate::episode::{Episode, Outcome, TargetResult, Trace};

/// What one cell of the map is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cell {
    /// Free floor.
    Free,
    /// Blocked: a wall or furniture.
    Occupied,
    /// Not observed (a map built by a robot; the simulator's map has none).
    Unknown,
}

/// One search target as the picture shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetView {
    /// Class name.
    pub class: String,
    /// Whether the world holds an object of the class; `None` without the ground truth.
    pub in_world: Option<bool>,
    /// What became of it. Without the ground truth, [`Outcome::Absent`] means "declared
    /// absent" (whether rightly is not known) and [`Outcome::Missed`] "neither found nor
    /// declared absent".
    pub outcome: Outcome,
    /// Frame of the finding or the declaration.
    pub frame: Option<u64>,
    /// Where the target was detected (m, map frame: the semantic stage's most confident
    /// detection of the class), for a found target.
    pub detected_m: Option<[f64; 2]>,
}

impl TargetView {
    /// The target's outcome in words, e.g. `cup: found at frame 12`.
    pub fn describe(&self) -> String {
        let at = self.frame.map_or(String::new(), |f| format!(" at frame {f}"));
        let class = &self.class;
        match (self.outcome, self.in_world) {
            (Outcome::Found, _) => format!("{class}: found{at}"),
            (Outcome::Absent, Some(false)) => format!("{class}: declared absent{at} (correct)"),
            (Outcome::Absent | Outcome::FalseAbsent, Some(true)) | (Outcome::FalseAbsent, None) => {
                format!("{class}: declared absent{at}, but present")
            }
            (Outcome::Absent | Outcome::FalseAbsent, _) => format!("{class}: declared absent{at}"),
            (Outcome::Missed, Some(true)) => format!("{class}: missed (present)"),
            (Outcome::Missed, Some(false)) => format!("{class}: missed (absent, not declared)"),
            (Outcome::Missed, None) => format!("{class}: not found, not declared absent"),
        }
    }
}

/// Everything the picture of one episode draws. Cells are row-major (index row · width +
/// col), positions in metres in the map frame: x along the columns, y along the rows, the
/// grid's corner at (0, 0).
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeView {
    /// The caption's first line (what the episode is, and how it went).
    pub title: String,
    /// Map width (cells).
    pub width: usize,
    /// Map height (cells).
    pub height: usize,
    /// Cell side (m).
    pub resolution_m: f64,
    /// Every cell of the map.
    pub cells: Vec<Cell>,
    /// The furniture (class name, footprint `[x0, y0, x1, y1]` in m): occupied cells inside a
    /// footprint are drawn as furniture, the others as walls. `None` when not known (no ground
    /// truth): every occupied cell is drawn alike.
    pub furniture: Option<Vec<(String, [f64; 4])>>,
    /// The free cells the camera looked at by the end; `None` when not known.
    pub looked: Option<Vec<bool>>,
    /// Each open target's belief at the end (class name, one value per cell: the value map
    /// the policy used); the first is drawn.
    pub beliefs: Vec<(String, Vec<f64>)>,
    /// Every object of the world (class name, position in m); `None` without the ground truth.
    pub objects: Option<Vec<(String, [f64; 2])>>,
    /// The robot's cell, frame by frame.
    pub path: Vec<usize>,
    /// The search targets, in the semantic stage's order.
    pub targets: Vec<TargetView>,
    /// What the picture could not show and why, one line each (shown in the legend).
    pub notes: Vec<String>,
}

impl EpisodeView {
    /// The view of an episode run in process: the trace's map, furniture, looks and
    /// beliefs, the world's objects, the episode's path and targets.
    pub fn from_episode(trace: &Trace, episode: &Episode) -> EpisodeView {
        let verdict = if episode.success { "success" } else { "failure" };
        let title = format!(
            "SAREx episode, seed {}: {} steps, ended: {}, {verdict}; path {:.2} m (shortest {:.2} m)",
            episode.seed, episode.steps, episode.ended, episode.taken_m, episode.shortest_m
        );
        let target = |t: &TargetResult| TargetView {
            class: t.class.clone(),
            in_world: Some(t.in_world),
            outcome: t.outcome,
            frame: t.frame,
            detected_m: trace
                .detected
                .iter()
                .find(|(class, _)| *class == t.class)
                .map(|&(_, p)| p)
                .filter(|_| t.outcome == Outcome::Found),
        };
        EpisodeView {
            title,
            width: trace.width,
            height: trace.height,
            resolution_m: trace.resolution_m,
            cells: trace
                .occupied
                .iter()
                .map(|&o| if o { Cell::Occupied } else { Cell::Free })
                .collect(),
            furniture: Some(trace.furniture.clone()),
            looked: Some(trace.looked.clone()),
            beliefs: trace.beliefs.clone(),
            objects: Some(trace.objects.clone()),
            path: episode.path.clone(),
            targets: episode.targets.iter().map(target).collect(),
            notes: Vec::new(),
        }
    }

    /// Length (m) of the path: cell changes times the cell side.
    pub fn path_m(&self) -> f64 {
        self.path.windows(2).filter(|p| p[0] != p[1]).count() as f64 * self.resolution_m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outcomes_read_as_what_is_known() {
        let t = |outcome, in_world| TargetView {
            class: "cup".into(),
            in_world,
            outcome,
            frame: Some(4),
            detected_m: None,
        };
        assert_eq!(t(Outcome::Found, None).describe(), "cup: found at frame 4");
        assert_eq!(
            t(Outcome::Absent, Some(false)).describe(),
            "cup: declared absent at frame 4 (correct)"
        );
        assert_eq!(
            t(Outcome::FalseAbsent, Some(true)).describe(),
            "cup: declared absent at frame 4, but present"
        );
        assert_eq!(
            t(Outcome::Absent, None).describe(),
            "cup: declared absent at frame 4"
        );
        assert_eq!(
            t(Outcome::Missed, None).describe(),
            "cup: not found, not declared absent"
        );
        assert_eq!(t(Outcome::Missed, Some(true)).describe(), "cup: missed (present)");
    }
}

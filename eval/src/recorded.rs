//! An episode from a recording: what [`crate::plot::episode_view`] draws, built from the
//! messages of an MCAP file (`sarex run --record`, `sarex run --plot`, `sarex play --plot`)
//! instead of from an episode run in process.
//!
//! The picture reads five payload types, each from the first topic of its type:
//!
//! | type | what it gives |
//! |---|---|
//! | `sarex/OccupancyMap/v1` | the map (the last one) |
//! | `sarex/RobotPose/v1` | the path: the robot's cell at each frame |
//! | `sarex/SemanticState/v1` | the targets and the frame each was found at (the last state), and where it was detected |
//! | `sarex/BasisMaps/v2` | the looked-at cells and each open target's belief (the last basis), and the frame each target was first declared absent |
//! | `sarex/WorldTruth/v1` | the objects with their class names, the furniture, whether each target is in the world |
//!
//! Without a truth topic the objects are not drawn, class ids stand for names and target
//! outcomes say only what the stages knew; without a basis there are no looks, beliefs or
//! absences. What is missing is said in the view's [`notes`](EpisodeView::notes), which the
//! picture's legend shows. [`EpisodeMessages`] gathers the messages one at a time (so a
//! caller can feed it any message set); [`from_recording`] reads a file into it.

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::Path;

use sarex_ipc_types::{
    BasisMaps, CELL_OCCUPIED, CELL_UNKNOWN, OccupancyMap, RobotPose, SampleHeader, SemanticState, WorldTruth,
};
use sarex_record::codec::{self, BasisWire, Decoded, MapWire, Recordable, StateWire, TruthWire};
use sarex_record::read::{self, Channel, DamageKind, Message, Metadata, ReadOutcome, Visitor};

use crate::episode::Outcome;
use crate::view::{Cell, EpisodeView, TargetView};

/// The payload types the picture reads.
pub const TYPES: [&str; 5] = [
    OccupancyMap::TYPE_NAME,
    RobotPose::TYPE_NAME,
    SemanticState::TYPE_NAME,
    BasisMaps::TYPE_NAME,
    WorldTruth::TYPE_NAME,
];

/// Why a recording gives no picture.
#[derive(Debug, thiserror::Error)]
pub enum RecordingViewError {
    /// The bytes are not an MCAP file.
    #[error("not an MCAP recording: {0}")]
    NotMcap(String),
    /// The recording holds no occupancy map, so there is nothing to draw on.
    #[error("the recording has no occupancy map (no `sarex/OccupancyMap/v1` topic): nothing to draw on{}", .topics)]
    NoMap {
        /// `"; its topics: a, b"`, or empty.
        topics: String,
    },
}

/// Where the episode comes from, for the picture's title, and class names when the messages
/// carry none.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct About {
    /// The pipeline's name.
    pub pipeline: Option<String>,
    /// The run's seed.
    pub seed: Option<u64>,
    /// Where the messages came from (a file name), if the title should say.
    pub source: Option<String>,
    /// Class names by id, used when no truth names them, and where they come from (e.g. the
    /// semantic model file the recorded pipeline names).
    pub class_names: Option<(Vec<String>, String)>,
}

/// The messages of one episode that its picture needs, gathered in file order.
#[derive(Debug, Default)]
pub struct EpisodeMessages {
    map: Option<MapWire<'static>>,
    /// (frame, the robot's cell).
    poses: Vec<(u64, u32)>,
    /// The last basis, with its frame.
    basis: Option<(u64, BasisWire<'static>)>,
    /// Each class declared absent, with the frame of the first basis that declared it.
    declared: Vec<(u16, u64)>,
    state: Option<StateWire<'static>>,
    truth: Option<TruthWire<'static>>,
}

impl EpisodeMessages {
    /// No messages yet.
    pub fn new() -> EpisodeMessages {
        EpisodeMessages::default()
    }

    /// Whether a world truth was pushed.
    pub fn has_truth(&self) -> bool {
        self.truth.is_some()
    }

    /// Takes one message: a map, pose, semantic state, basis or truth (anything else is
    /// passed over). A later map, state, basis or truth replaces an earlier one.
    pub fn push(&mut self, header: &SampleHeader, message: Decoded) {
        match message {
            Decoded::Map(map) => self.map = Some(map),
            Decoded::Pose(pose) => self.poses.push((header.frame, pose.cell)),
            Decoded::State(state) => self.state = Some(state),
            Decoded::Truth(truth) => self.truth = Some(truth),
            Decoded::Basis(basis) => {
                for &class in basis.absent.iter() {
                    if !self.declared.iter().any(|&(c, _)| c == class) {
                        self.declared.push((class, header.frame));
                    }
                }
                self.basis = Some((header.frame, basis));
            }
            _ => {}
        }
    }

    /// The view of the episode.
    ///
    /// # Errors
    /// [`RecordingViewError::NoMap`] when no map was pushed.
    pub fn view(self, about: &About) -> Result<EpisodeView, RecordingViewError> {
        let map = self.map.ok_or(RecordingViewError::NoMap {
            topics: String::new(),
        })?;
        let (width, height) = (map.width as usize, map.height as usize);
        let n = width * height;
        let resolution_m = f64::from(map.resolution_m);
        let origin = [f64::from(map.origin_x_m), f64::from(map.origin_y_m)];
        // (positions relative to the grid's corner, which the picture puts at (0, 0))
        let local = |p: [f32; 2]| [f64::from(p[0]) - origin[0], f64::from(p[1]) - origin[1]];
        let cells: Vec<Cell> = map
            .cells
            .iter()
            .map(|&c| match c {
                CELL_OCCUPIED => Cell::Occupied,
                CELL_UNKNOWN => Cell::Unknown,
                _ => Cell::Free,
            })
            .collect();
        let mut notes = Vec::new();

        let truth = self.truth.as_ref();
        let fallback = about.class_names.as_ref();
        let name = |id: u16| {
            truth
                .and_then(|t| t.class_name(id))
                .or_else(|| {
                    fallback
                        .and_then(|(names, _)| names.get(usize::from(id)))
                        .map(String::as_str)
                })
                .map_or_else(|| format!("class {id}"), str::to_owned)
        };
        match truth {
            None => notes.push(format!(
                "no ground truth recorded (sarex/WorldTruth/v1): the objects, the furniture and \
                 whether each target is in the world are not known; {}",
                fallback.map_or_else(
                    || "classes by id".to_owned(),
                    |(_, from)| format!("class names from {from}")
                )
            )),
            Some(t) if (t.objects.len() as u32) < t.total_objects => notes.push(format!(
                "the truth holds {} of the world's {} objects",
                t.objects.len(),
                t.total_objects
            )),
            Some(_) => {}
        }
        let objects = truth.map(|t| {
            t.objects
                .iter()
                .map(|o| (name(o.class_id), local([o.position_m[0], o.position_m[1]])))
                .collect::<Vec<_>>()
        });
        let furniture = truth.map(|t| {
            t.furniture
                .iter()
                .map(|f| {
                    let ([x0, y0], [x1, y1]) = (local(f.min_m), local(f.max_m));
                    (name(f.class_id), [x0, y0, x1, y1])
                })
                .collect::<Vec<_>>()
        });
        // Whether the world holds class `c`: not known without the truth, nor when the truth
        // left objects out and names none of the class.
        let in_world = |c: u16| {
            truth.and_then(|t| {
                let holds = t.objects.iter().any(|o| o.class_id == c);
                (holds || t.objects.len() as u32 >= t.total_objects).then_some(holds)
            })
        };

        // The path, in frame order.
        let mut poses = self.poses;
        poses.sort_by_key(|&(frame, _)| frame);
        let outside = poses.iter().filter(|&&(_, c)| c as usize >= n).count();
        if outside > 0 {
            notes.push(format!("{outside} poses outside the map left out of the path"));
        }
        let path: Vec<usize> = poses
            .iter()
            .map(|&(_, c)| c as usize)
            .filter(|&c| c < n)
            .collect();
        if path.is_empty() {
            notes.push("no pose recorded (sarex/RobotPose/v1): no path".to_owned());
        }

        // Looks and beliefs, from the last basis (when it covers the map).
        let basis = match self.basis {
            Some((_, b)) if b.width as usize == width && b.height as usize == height => Some(b),
            Some((_, b)) => {
                notes.push(format!(
                    "the basis is {} × {} cells, the map {width} × {height}: looks and beliefs left out",
                    b.width, b.height
                ));
                None
            }
            None => {
                notes.push(
                    "no basis recorded (sarex/BasisMaps/v2): looked-at cells, beliefs and \
                     absence declarations not known"
                        .to_owned(),
                );
                None
            }
        };
        let looked = basis
            .as_ref()
            .map(|b| b.looked.iter().map(|&l| l != 0).collect::<Vec<bool>>());
        let beliefs: Vec<(String, Vec<f64>)> = basis
            .as_ref()
            .map(|b| {
                b.targets
                    .iter()
                    .enumerate()
                    .filter_map(|(k, &class)| {
                        let row = b.features.get(k * n..(k + 1) * n)?;
                        Some((name(class), row.iter().map(|&v| f64::from(v)).collect()))
                    })
                    .collect()
            })
            .unwrap_or_default();

        // The targets, from the last semantic state.
        let state = self.state.as_ref();
        if state.is_none() {
            notes.push("no semantic state recorded (sarex/SemanticState/v1): no targets".to_owned());
        }
        let targets: Vec<TargetView> = state
            .map(|st| {
                st.targets
                    .iter()
                    .zip(st.found_frame.iter())
                    .map(|(&class, &found)| {
                        let in_world = in_world(class);
                        let declared = self.declared.iter().find(|&&(c, _)| c == class);
                        let (outcome, frame) = if found != u64::MAX {
                            (Outcome::Found, Some(found))
                        } else if let Some(&(_, at)) = declared {
                            let outcome = if in_world == Some(true) {
                                Outcome::FalseAbsent
                            } else {
                                Outcome::Absent
                            };
                            (outcome, Some(at))
                        } else {
                            (Outcome::Missed, None)
                        };
                        let detected_m = (outcome == Outcome::Found)
                            .then(|| st.position_m.get(usize::from(class)))
                            .flatten()
                            .map(|p| local([p[0], p[1]]));
                        TargetView {
                            class: name(class),
                            in_world,
                            outcome,
                            frame,
                            detected_m,
                        }
                    })
                    .collect()
            })
            .unwrap_or_default();

        // The title: what the episode is, and how it ended.
        let mut what = "SAREx episode".to_owned();
        if let Some(pipeline) = &about.pipeline {
            what += &format!(" of {pipeline}");
        }
        if let Some(seed) = about.seed {
            what += &format!(", seed {seed}");
        }
        if let Some(source) = &about.source {
            what += &format!(" ({source})");
        }
        let frames = poses.last().map_or(0, |&(f, _)| f + 1);
        let done = basis.as_ref().is_some_and(|b| b.episode_done != 0)
            || (!targets.is_empty() && targets.iter().all(|t| t.outcome != Outcome::Missed));
        let mut title = format!(
            "{what}: {frames} frames, {}",
            if done {
                "ended: done"
            } else {
                "not over by the last frame"
            }
        );
        if truth.is_some() {
            let success = !targets.is_empty()
                && targets
                    .iter()
                    .all(|t| matches!(t.outcome, Outcome::Found | Outcome::Absent));
            title += if success { ", success" } else { ", failure" };
        }
        let view = EpisodeView {
            title,
            width,
            height,
            resolution_m,
            cells,
            furniture,
            looked,
            beliefs,
            objects,
            path,
            targets,
            notes,
        };
        let path_m = view.path_m();
        Ok(EpisodeView {
            title: format!("{}; path {path_m:.2} m", view.title),
            ..view
        })
    }
}

/// The object names of the semantic model that the pipeline file `text` (at `path`) gives its
/// semantic stage, and the model file's path; `None` when any of that cannot be found.
fn model_names(text: &str, path: Option<&Path>) -> Option<(Vec<String>, String)> {
    let stages = sarex_pipeline::outline(text).ok()?;
    let stage = stages.iter().find(|s| s.kind.as_deref() == Some("semantic"))?;
    let model = Path::new(stage.params.get("model")?.as_str()?);
    let model = if model.is_absolute() {
        model.to_path_buf()
    } else {
        path?.parent()?.join(model)
    };
    let loaded = sarex_semantic_stage::load_model(&model).ok()?;
    Some((loaded.objects, model.display().to_string()))
}

/// Reads the episode of the recording `bytes`: the first topic of each type in [`TYPES`],
/// and the `sarex.run` metadata (pipeline, seed) for the title, with `source` in it. A damaged
/// file gives the view of what was readable; how reading went is returned beside it (and a
/// message that does not decode is left out and said in the notes).
///
/// # Errors
/// [`RecordingViewError::NotMcap`] for bytes that are not MCAP, [`RecordingViewError::NoMap`]
/// for a recording without a map.
pub fn from_recording(
    bytes: &[u8],
    source: Option<&str>,
) -> Result<(EpisodeView, ReadOutcome), RecordingViewError> {
    struct Gather {
        messages: EpisodeMessages,
        /// The topic read for each type.
        chosen: BTreeMap<String, String>,
        /// Topics of a type already read from another topic.
        ignored: Vec<String>,
        undecoded: BTreeMap<String, (u64, String)>,
        topics: Vec<String>,
        about: About,
        pipeline_text: Option<String>,
        pipeline_path: Option<String>,
    }
    impl Visitor<'_> for Gather {
        fn attachment(&mut self, attachment: read::Attachment<'_>) {
            if attachment.name == "pipeline.toml" {
                self.pipeline_text = Some(String::from_utf8_lossy(attachment.data).into_owned());
            }
        }
        fn channel(&mut self, channel: &std::sync::Arc<Channel>) {
            self.topics.push(channel.topic.clone());
        }
        fn message(&mut self, m: &Message<'_>) -> ControlFlow<()> {
            let Some(schema) = m.channel.schema.as_ref().map(|s| s.name.as_str()) else {
                return ControlFlow::Continue(());
            };
            if !TYPES.contains(&schema) {
                return ControlFlow::Continue(());
            }
            let chosen = self
                .chosen
                .entry(schema.to_owned())
                .or_insert_with(|| m.channel.topic.clone());
            if *chosen != m.channel.topic {
                if !self.ignored.contains(&m.channel.topic) {
                    self.ignored.push(m.channel.topic.clone());
                }
                return ControlFlow::Continue(());
            }
            match codec::decode(schema, m.data) {
                Ok((header, decoded)) => self.messages.push(&header, decoded),
                Err(e) => {
                    let entry = self
                        .undecoded
                        .entry(m.channel.topic.clone())
                        .or_insert((0, e.to_string()));
                    entry.0 += 1;
                }
            }
            ControlFlow::Continue(())
        }
        fn metadata(&mut self, metadata: Metadata) {
            if metadata.name == "sarex.run" {
                self.about.pipeline = metadata.entries.get("pipeline").cloned();
                self.about.seed = metadata.entries.get("seed").and_then(|s| s.parse().ok());
                self.pipeline_path = metadata.entries.get("pipeline_path").cloned();
            }
        }
    }
    let mut gather = Gather {
        messages: EpisodeMessages::new(),
        chosen: BTreeMap::new(),
        ignored: Vec::new(),
        undecoded: BTreeMap::new(),
        topics: Vec::new(),
        about: About {
            source: source.map(str::to_owned),
            ..About::default()
        },
        pipeline_text: None,
        pipeline_path: None,
    };
    let outcome = read::scan(bytes, &mut gather);
    if let Some(damage) = outcome.damage.as_ref().filter(|d| d.kind == DamageKind::NotMcap) {
        return Err(RecordingViewError::NotMcap(damage.message.clone()));
    }
    let Gather {
        messages,
        ignored,
        undecoded,
        mut topics,
        mut about,
        pipeline_text,
        pipeline_path,
        ..
    } = gather;
    if !messages.has_truth() {
        about.class_names = pipeline_text
            .as_deref()
            .and_then(|text| model_names(text, pipeline_path.as_deref().map(Path::new)));
    }
    topics.sort();
    topics.dedup();
    let mut view = messages.view(&about).map_err(|e| match e {
        RecordingViewError::NoMap { .. } if !topics.is_empty() => RecordingViewError::NoMap {
            topics: format!("; its topics: {}", topics.join(", ")),
        },
        e => e,
    })?;
    for (topic, (count, error)) in undecoded {
        view.notes.push(format!(
            "{count} messages of {topic} do not decode ({error}): left out"
        ));
    }
    if !ignored.is_empty() {
        view.notes.push(format!(
            "read one topic per type; not read: {}",
            ignored.join(", ")
        ));
    }
    if let Some(damage) = &outcome.damage {
        view.notes.push(format!(
            "the recording is damaged at byte {}: drawn from what precedes it",
            damage.offset
        ));
    }
    Ok((view, outcome))
}

#[cfg(test)]
mod tests {
    use std::borrow::Cow;

    use sarex_ipc_types::{CELL_FREE, TruthFurniture, TruthObject};

    use super::*;

    fn at(frame: u64) -> SampleHeader {
        SampleHeader {
            frame,
            ..SampleHeader::default()
        }
    }

    /// A 4 × 3 map of 0.5 m cells, a wall at cell 7.
    fn map() -> Decoded {
        let mut cells = vec![CELL_FREE; 12];
        cells[7] = CELL_OCCUPIED;
        Decoded::Map(MapWire {
            width: 4,
            height: 3,
            resolution_m: 0.5,
            origin_x_m: 0.0,
            origin_y_m: 0.0,
            cells: Cow::Owned(cells),
        })
    }

    fn pose(cell: u32) -> Decoded {
        Decoded::Pose(RobotPose {
            cell,
            ..RobotPose::default()
        })
    }

    /// Targets cup (class 1), plant (2) and fork (3); the cup found at frame 2.
    fn state() -> Decoded {
        let mut position_m = vec![[0.0; 3]; 4];
        position_m[1] = [1.2, 0.7, 0.9];
        Decoded::State(StateWire {
            concept_p: Cow::Owned(vec![1.0]),
            confidence: Cow::Owned(vec![0.0, 0.9, 0.0, 0.0]),
            position_m: Cow::Owned(position_m),
            neediness: Cow::Owned(vec![0.0; 4]),
            search_order: Cow::Owned(vec![]),
            targets: Cow::Owned(vec![1, 2, 3]),
            found_frame: Cow::Owned(vec![2, u64::MAX, u64::MAX]),
        })
    }

    /// A basis of one value map (for `target`), with `absent` declared.
    fn basis(target: u16, absent: &[u16]) -> Decoded {
        let mut looked = vec![0; 12];
        looked[..4].fill(1);
        Decoded::Basis(BasisWire {
            width: 4,
            height: 3,
            num_values: 1,
            num_costmaps: 0,
            episode_done: 0,
            targets: Cow::Owned(vec![target]),
            num_explore: 0,
            absent: Cow::Owned(absent.to_vec()),
            in_house: Cow::Owned(vec![1.0]),
            blocked: Cow::Owned(vec![0; 12]),
            looked: Cow::Owned(looked),
            features: Cow::Owned((0..12).map(|i| i as f32).collect()),
        })
    }

    /// A world holding a table (0), the cup (1) and the fork (3), but no plant (2).
    fn truth() -> Decoded {
        let object = |class_id, x, y| TruthObject {
            class_id,
            position_m: [x, y, 0.8],
            ..TruthObject::default()
        };
        Decoded::Truth(TruthWire {
            total_objects: 3,
            objects: Cow::Owned(vec![
                object(0, 1.75, 1.25),
                object(1, 1.25, 0.75),
                object(3, 0.25, 1.25),
            ]),
            total_furniture: 1,
            furniture: Cow::Owned(vec![TruthFurniture {
                class_id: 0,
                height_m: 0.7,
                min_m: [1.5, 1.0],
                max_m: [2.0, 1.5],
                ..TruthFurniture::default()
            }]),
            class_names: ["table", "cup", "plant", "fork"].map(String::from).to_vec(),
        })
    }

    /// The episode of the messages, pushed in the order given.
    fn gathered(messages: Vec<(u64, Decoded)>) -> EpisodeView {
        let mut gather = EpisodeMessages::new();
        for (frame, m) in messages {
            gather.push(&at(frame), m);
        }
        gather
            .view(&About {
                pipeline: Some("default".into()),
                seed: Some(3),
                ..About::default()
            })
            .unwrap()
    }

    #[test]
    fn the_view_of_hand_made_messages_has_their_path_and_outcomes() {
        // Poses out of order (the recorder drains topics one after the other), the plant
        // declared absent at frame 3 and still so at 4, the fork neither found nor declared.
        let view = gathered(vec![
            (0, map()),
            (0, truth()),
            (1, pose(1)),
            (0, pose(0)),
            (2, pose(5)),
            (3, pose(5)),
            (4, pose(6)),
            (2, basis(2, &[])),
            (3, basis(3, &[2])),
            (4, basis(3, &[2])),
            (4, state()),
        ]);
        assert_eq!(view.path, [0, 1, 5, 5, 6]);
        assert_eq!((view.width, view.height, view.resolution_m), (4, 3, 0.5));
        assert_eq!(view.cells[7], Cell::Occupied);
        assert_eq!(view.cells[6], Cell::Free);
        let outcomes: Vec<(&str, Option<bool>, Outcome, Option<u64>)> = view
            .targets
            .iter()
            .map(|t| (t.class.as_str(), t.in_world, t.outcome, t.frame))
            .collect();
        assert_eq!(
            outcomes,
            [
                ("cup", Some(true), Outcome::Found, Some(2)),
                ("plant", Some(false), Outcome::Absent, Some(3)),
                ("fork", Some(true), Outcome::Missed, None),
            ]
        );
        assert_eq!(view.targets[0].detected_m, Some([1.2f32 as f64, 0.7f32 as f64]));
        assert_eq!(view.targets[1].detected_m, None);
        // the last basis: its target's belief and its looks
        assert_eq!(view.beliefs.len(), 1);
        assert_eq!(view.beliefs[0].0, "fork");
        assert_eq!(view.beliefs[0].1[11], 11.0);
        assert_eq!(
            view.looked.as_ref().unwrap()[..5],
            [true, true, true, true, false]
        );
        let objects = view.objects.as_ref().unwrap();
        assert_eq!(objects[1], ("cup".to_owned(), [1.25, 0.75f32 as f64]));
        assert_eq!(view.furniture.as_ref().unwrap()[0].0, "table");
        assert!(view.notes.is_empty(), "{:?}", view.notes);
        assert!(
            view.title
                .starts_with("SAREx episode of default, seed 3: 5 frames"),
            "{}",
            view.title
        );
        assert!(
            view.title
                .contains("5 frames, not over by the last frame, failure"),
            "{}",
            view.title
        );
        // path 0 → 1 → 5 → 6: three moves of 0.5 m
        assert!(view.title.ends_with("path 1.50 m"), "{}", view.title);
    }

    #[test]
    fn a_present_target_declared_absent_is_a_false_absence_and_without_truth_only_declared() {
        let messages = |with_truth: bool| {
            let mut m = vec![(0, map()), (0, pose(0)), (1, basis(3, &[3])), (1, state())];
            if with_truth {
                m.push((0, truth()));
            }
            m
        };
        let view = gathered(messages(true));
        assert_eq!(view.targets[2].outcome, Outcome::FalseAbsent);
        assert_eq!(
            view.targets[2].describe(),
            "fork: declared absent at frame 1, but present"
        );

        let view = gathered(messages(false));
        assert_eq!(view.objects, None);
        assert_eq!(view.furniture, None);
        let fork = &view.targets[2];
        assert_eq!(
            (fork.class.as_str(), fork.in_world, fork.outcome),
            ("class 3", None, Outcome::Absent)
        );
        assert_eq!(
            view.targets[1].describe(),
            "class 2: not found, not declared absent"
        );
        assert!(
            view.notes
                .iter()
                .any(|n| n.starts_with("no ground truth recorded"))
        );
        assert!(!view.title.contains("success") && !view.title.contains("failure"));
    }

    #[test]
    fn without_truth_class_names_come_from_the_model_the_recorded_pipeline_names() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../pipelines/default.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        let (names, from) = model_names(&text, Some(&path)).unwrap();
        // (the household model names the simulator's classes, in its order)
        let household = sarex_core::generate::vocabulary::Vocabulary::household().class_names();
        assert_eq!(names, household);
        assert!(from.ends_with("household.json"), "{from}");
        // a relative model path needs the pipeline file's place
        assert!(model_names(&text, None).is_none());
        assert!(model_names("not toml [", Some(&path)).is_none());

        let mut gather = EpisodeMessages::new();
        for (frame, m) in [(0, map()), (0, pose(0)), (1, state())] {
            gather.push(&at(frame), m);
        }
        let view = gather
            .view(&About {
                class_names: Some((names, from)),
                ..About::default()
            })
            .unwrap();
        assert_eq!(view.targets[0].class, household[1]);
        assert!(view.notes[0].contains("class names from"), "{:?}", view.notes);
    }

    #[test]
    fn without_a_map_there_is_nothing_to_draw_on_and_without_a_basis_no_looks() {
        let mut gather = EpisodeMessages::new();
        gather.push(&at(0), pose(0));
        assert!(matches!(
            gather.view(&About::default()),
            Err(RecordingViewError::NoMap { .. })
        ));
        let view = gathered(vec![(0, map()), (0, pose(2)), (0, state()), (0, truth())]);
        assert_eq!(view.looked, None);
        assert!(view.beliefs.is_empty());
        assert!(view.notes.iter().any(|n| n.starts_with("no basis recorded")));
    }
}

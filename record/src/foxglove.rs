//! Channels Foxglove shows without plugins, derived from sarex messages.
//!
//! A sarex channel is bincode ([`crate::codec`]), which no viewer decodes. For each payload type
//! this module names the JSON channels (message encoding `json`, schema encoding `jsonschema`)
//! that carry the same sample in a form Foxglove's panels understand, and converts decoded
//! messages into them. Derived channels are named after their source topic: `<topic>/foxglove`,
//! or `<topic>/<what>` for a second view of the same sample.
//!
//! | payload | derived channel | schema |
//! |---|---|---|
//! | `OccupancyMap` | `<topic>/foxglove` | `foxglove.Grid`, field `occupancy` (UINT8: 0 free, 1 occupied, 255 unknown) |
//! | `BasisMaps` | `<topic>/foxglove` | `foxglove.Grid`, one FLOAT32 field per basis function: `value_<class id>`, …, `explore`, `clearance_<h>`, … |
//! | `ValueGrid` | `<topic>/foxglove` | `foxglove.Grid`, fields `value` (FLOAT32) and `policy` (UINT8: action, 255 none) |
//! | `DepthFrame` | `<topic>/foxglove` | `foxglove.RawImage`, `16UC1` (mm) |
//! | `SegmentationFrame` | `<topic>/foxglove`, `<topic>/confidence` | `foxglove.RawImage`, class ids `16UC1` (65535 background); confidence `mono8` |
//! | `RobotPose` | `<topic>/foxglove` | `foxglove.PoseInFrame` |
//! | `WorldTruth` | `<topic>/foxglove` | `foxglove.SceneUpdate`: one entity `world_truth`, a sphere and a text label (the class name) per object, a cube per piece of furniture |
//! | detections, semantic state, target estimates, actions, stats | `<topic>/foxglove` | `sarex.json.<Type>` (plain JSON, schema below) |
//!
//! One Grid per basis message, with a field per function, rather than a channel per
//! function: the number of value maps changes during an episode (a found target drops out),
//! so per-function channels would come and go, while the Grid layer picks its colour field
//! from a list of the message's fields. Cells are interleaved: `cell_stride` = 4 · functions.
//!
//! **The map frame.** Grid cell (row r, column c), index `r · width + c`, has its centre at
//! x = origin_x + (c + ½)·res, y = origin_y + (r + ½)·res (`stages/sensor-bridge/src/sim.rs`):
//! row 0 at the lowest y, columns along +x, rows along +y. A `foxglove.Grid` fills its rows
//! along +x from its pose, row 0 first, rows stepping along +y; so the pose is the map's
//! corner (origin_x, origin_y, 0) with the identity orientation, and the cell size is `res`.
//! Basis maps and value grids carry no geometry: they take that of the last occupancy map the
//! [`Converter`] saw (see [`Converter::set_geometry`]); until then, the origin and 1 m cells.
//!
//! Grids, poses and the plain JSON messages have `frame_id` [`MAP_FRAME`]; images have
//! [`CAMERA_FRAME`] (a RawImage's frame is its camera's optical frame, not the map). Every
//! message's `timestamp` is the sample's publish time on the recording's clock (ns since the
//! Unix epoch), as `{sec, nsec}`; binary fields are base64 strings with
//! `"contentEncoding": "base64"`; numbers are little-endian.

use std::collections::HashMap;

use sarex_ipc_types::SampleHeader;
use serde_json::{Value, json};

use crate::codec::{self, CodecError, Decoded};
use crate::write::{RecordingWriter, WriteError};

/// Message encoding of the derived channels.
pub const MESSAGE_ENCODING: &str = "json";
/// Schema encoding of the derived channels.
pub const SCHEMA_ENCODING: &str = "jsonschema";
/// `frame_id` of grids, poses and plain JSON messages.
pub const MAP_FRAME: &str = "map";
/// `frame_id` of images.
pub const CAMERA_FRAME: &str = "camera";

/// The channel metadata key naming a derived channel's source topic.
pub const DERIVED_FROM: &str = "sarex.derived_from";

/// `foxglove.NumericType` UINT8.
pub const UINT8: u32 = 1;
/// `foxglove.NumericType` UINT16.
pub const UINT16: u32 = 3;
/// `foxglove.NumericType` FLOAT32.
pub const FLOAT32: u32 = 7;

/// One channel derived from a sarex topic.
#[derive(Debug, Clone, PartialEq)]
pub struct DerivedChannel {
    /// Its topic: `<source topic>/foxglove` or `<source topic>/<what>`.
    pub topic: String,
    /// Its schema name, e.g. `foxglove.Grid`.
    pub schema_name: &'static str,
    /// Its JSON schema (text).
    pub schema: String,
}

/// What each payload type turns into: (topic suffix, schema name, schema) per derived channel.
fn outputs(type_name: &str) -> Vec<(&'static str, &'static str, Value)> {
    let name = |n: &str| n == type_name;
    if name(sarex_ipc_types::type_names::OCCUPANCY_MAP)
        || name(sarex_ipc_types::type_names::BASIS_MAPS)
        || name(sarex_ipc_types::type_names::VALUE_GRID)
    {
        vec![("foxglove", "foxglove.Grid", grid_schema())]
    } else if name(sarex_ipc_types::type_names::DEPTH_FRAME) {
        vec![("foxglove", "foxglove.RawImage", raw_image_schema())]
    } else if name(sarex_ipc_types::type_names::SEGMENTATION_FRAME) {
        vec![
            ("foxglove", "foxglove.RawImage", raw_image_schema()),
            ("confidence", "foxglove.RawImage", raw_image_schema()),
        ]
    } else if name(sarex_ipc_types::type_names::ROBOT_POSE) {
        vec![("foxglove", "foxglove.PoseInFrame", pose_in_frame_schema())]
    } else if name(sarex_ipc_types::type_names::WORLD_TRUTH) {
        vec![("foxglove", "foxglove.SceneUpdate", scene_update_schema())]
    } else if name(sarex_ipc_types::type_names::DETECTIONS) {
        vec![("foxglove", "sarex.json.Detections", detections_schema())]
    } else if name(sarex_ipc_types::type_names::SEMANTIC_STATE) {
        vec![("foxglove", "sarex.json.SemanticState", state_schema())]
    } else if name(sarex_ipc_types::type_names::TARGET_ESTIMATES) {
        vec![("foxglove", "sarex.json.TargetEstimates", targets_schema())]
    } else if name(sarex_ipc_types::type_names::ACTION_COMMAND) {
        vec![("foxglove", "sarex.json.ActionCommand", action_schema())]
    } else if name(sarex_ipc_types::type_names::STAGE_STATS) {
        vec![("foxglove", "sarex.json.StageStats", stats_schema())]
    } else {
        Vec::new()
    }
}

/// The channels derived from `topic` of payload type `type_name` (none for a type this
/// module does not know), in the order [`Converter::convert`] gives their messages.
pub fn derived_channels(topic: &str, type_name: &str) -> Vec<DerivedChannel> {
    outputs(type_name)
        .into_iter()
        .map(|(suffix, schema_name, schema)| DerivedChannel {
            topic: format!("{topic}/{suffix}"),
            schema_name,
            schema: schema.to_string(),
        })
        .collect()
}

/// Where the map grid lies in the map frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    /// Cell side (m).
    pub resolution_m: f64,
    /// Map-frame x (m) of the grid's corner.
    pub origin_x_m: f64,
    /// Map-frame y (m) of the grid's corner.
    pub origin_y_m: f64,
}

impl Default for Geometry {
    fn default() -> Self {
        Geometry {
            resolution_m: 1.0,
            origin_x_m: 0.0,
            origin_y_m: 0.0,
        }
    }
}

/// Turns decoded sarex messages into derived-channel messages. Keeps the geometry of the
/// last occupancy map it converted, for the grids that have none of their own.
#[derive(Debug, Clone, Default)]
pub struct Converter {
    geometry: Option<Geometry>,
}

impl Converter {
    /// A converter that has seen no map yet.
    pub fn new() -> Converter {
        Converter::default()
    }

    /// Places basis and value grids with `geometry` until the next occupancy map (e.g. the
    /// first map of a file, found before converting messages that precede it).
    pub fn set_geometry(&mut self, geometry: Geometry) {
        self.geometry = Some(geometry);
    }

    /// The geometry basis and value grids get now.
    pub fn geometry(&self) -> Geometry {
        self.geometry.unwrap_or_default()
    }

    /// The derived messages of one sample, one per [`derived_channels`] entry of its type
    /// and in that order. `stamp_ns` is the message time (ns since the Unix epoch).
    pub fn convert(&mut self, header: &SampleHeader, decoded: &Decoded, stamp_ns: u64) -> Vec<Value> {
        let ts = timestamp(stamp_ns);
        match decoded {
            Decoded::Map(m) => {
                let geometry = Geometry {
                    resolution_m: f64::from(m.resolution_m),
                    origin_x_m: f64::from(m.origin_x_m),
                    origin_y_m: f64::from(m.origin_y_m),
                };
                self.geometry = Some(geometry);
                let fields = [("occupancy", 0, UINT8)];
                vec![grid(&ts, geometry, m.width, 1, &fields, m.cells.to_vec())]
            }
            Decoded::Basis(b) => {
                let cells = b.width as usize * b.height as usize;
                let k = usize::from(b.num_values);
                let e = k + usize::from(b.num_explore);
                let n = e + usize::from(b.num_costmaps);
                let names: Vec<String> = (0..n)
                    .map(|i| match b.targets.get(i) {
                        Some(class) if i < k => format!("value_{class}"),
                        _ if i < k => format!("value_{i}"),
                        _ if i < e => "explore".to_owned(),
                        _ => format!("clearance_{}", i - e),
                    })
                    .collect();
                let fields: Vec<(&str, u32, u32)> = names
                    .iter()
                    .enumerate()
                    .map(|(i, name)| (name.as_str(), 4 * i as u32, FLOAT32))
                    .collect();
                let mut data = Vec::with_capacity(cells * n * 4);
                for cell in 0..cells {
                    for f in 0..n {
                        let v = b.features.get(f * cells + cell).copied().unwrap_or(0.0);
                        data.extend_from_slice(&v.to_le_bytes());
                    }
                }
                vec![grid(&ts, self.geometry(), b.width, 4 * n as u32, &fields, data)]
            }
            Decoded::Values(v) => {
                let cells = v.width as usize * v.height as usize;
                let mut data = Vec::with_capacity(cells * 8);
                for cell in 0..cells {
                    let value = v.values.get(cell).copied().unwrap_or(0.0);
                    let action = v.policy.get(cell).copied().unwrap_or(u8::MAX);
                    data.extend_from_slice(&value.to_le_bytes());
                    // the policy byte, padded so every value stays 4-byte aligned
                    data.extend_from_slice(&[action, 0, 0, 0]);
                }
                let fields = [("value", 0, FLOAT32), ("policy", 4, UINT8)];
                vec![grid(&ts, self.geometry(), v.width, 8, &fields, data)]
            }
            Decoded::Depth(d) => {
                let data = d.depth_mm.iter().flat_map(|v| v.to_le_bytes()).collect();
                vec![raw_image(
                    &ts,
                    d.intrinsics.width,
                    d.intrinsics.height,
                    "16UC1",
                    2,
                    data,
                )]
            }
            Decoded::Segmentation(s) => {
                let ids = s.class_id.iter().flat_map(|v| v.to_le_bytes()).collect();
                vec![
                    raw_image(&ts, s.width, s.height, "16UC1", 2, ids),
                    raw_image(&ts, s.width, s.height, "mono8", 1, s.confidence.to_vec()),
                ]
            }
            Decoded::Pose(p) => {
                let half = p.yaw_rad / 2.0;
                vec![json!({
                    "timestamp": ts,
                    "frame_id": MAP_FRAME,
                    "pose": {
                        "position": {"x": p.x_m, "y": p.y_m, "z": 0.0},
                        "orientation": {"x": 0.0, "y": 0.0, "z": half.sin(), "w": half.cos()},
                    },
                })]
            }
            Decoded::Truth(t) => vec![truth_scene(&ts, t)],
            Decoded::State(st) => {
                let mut payload = decoded.to_json();
                // "not found yet" is u64::MAX, which JavaScript numbers cannot hold: null.
                payload["found_frame"] = st
                    .found_frame
                    .iter()
                    .map(|&f| if f == u64::MAX { Value::Null } else { json!(f) })
                    .collect();
                vec![plain(&ts, header, payload)]
            }
            Decoded::Detections(_) | Decoded::Targets(_) | Decoded::Action(_) | Decoded::Stats(_) => {
                vec![plain(&ts, header, decoded.to_json())]
            }
        }
    }
}

/// Diameter (m) of the sphere that marks an object in the truth's scene.
const OBJECT_SPHERE_M: f64 = 0.08;

/// The world truth as a `foxglove.SceneUpdate`: one entity (`world_truth`, replacing the
/// previous one), a sphere at each object and its class name above it, and a box per piece of
/// furniture from the floor to its top. The message carries every field of the schema, the
/// unused lists empty.
fn truth_scene(ts: &Value, t: &codec::TruthWire<'_>) -> Value {
    let rgba = |r: f64, g: f64, b: f64, a: f64| json!({"r": r, "g": g, "b": b, "a": a});
    let at = |x: f64, y: f64, z: f64| {
        json!({
            "position": {"x": x, "y": y, "z": z},
            "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
        })
    };
    let name = |id: u16| {
        t.class_name(id)
            .map_or_else(|| format!("class {id}"), str::to_owned)
    };
    let spheres: Vec<Value> = t
        .objects
        .iter()
        .map(|o| {
            let [x, y, z] = o.position_m.map(f64::from);
            json!({
                "pose": at(x, y, z),
                "size": {"x": OBJECT_SPHERE_M, "y": OBJECT_SPHERE_M, "z": OBJECT_SPHERE_M},
                "color": rgba(0.9, 0.4, 0.0, 1.0),
            })
        })
        .collect();
    let texts: Vec<Value> = t
        .objects
        .iter()
        .map(|o| {
            let [x, y, z] = o.position_m.map(f64::from);
            json!({
                "pose": at(x, y, z + OBJECT_SPHERE_M),
                "billboard": true,
                "font_size": 14.0,
                "scale_invariant": true,
                "color": rgba(1.0, 1.0, 1.0, 1.0),
                "text": name(o.class_id),
            })
        })
        .collect();
    let cubes: Vec<Value> = t
        .furniture
        .iter()
        .map(|f| {
            let [x0, y0] = f.min_m.map(f64::from);
            let [x1, y1] = f.max_m.map(f64::from);
            let h = f64::from(f.height_m);
            json!({
                "pose": at((x0 + x1) / 2.0, (y0 + y1) / 2.0, h / 2.0),
                "size": {"x": x1 - x0, "y": y1 - y0, "z": h},
                "color": rgba(0.55, 0.45, 0.35, 0.6),
            })
        })
        .collect();
    json!({
        "deletions": [],
        "entities": [{
            "timestamp": ts,
            "frame_id": MAP_FRAME,
            "id": "world_truth",
            "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": true,
            "metadata": [
                {"key": "total_objects", "value": t.total_objects.to_string()},
                {"key": "total_furniture", "value": t.total_furniture.to_string()},
            ],
            "arrows": [],
            "cubes": cubes,
            "spheres": spheres,
            "cylinders": [],
            "lines": [],
            "triangles": [],
            "texts": texts,
            "models": [],
        }],
    })
}

/// A message time as Foxglove's `{sec, nsec}`.
pub fn timestamp(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn grid(
    ts: &Value,
    g: Geometry,
    width: u32,
    cell_stride: u32,
    fields: &[(&str, u32, u32)],
    data: Vec<u8>,
) -> Value {
    json!({
        "timestamp": ts,
        "frame_id": MAP_FRAME,
        "pose": {
            "position": {"x": g.origin_x_m, "y": g.origin_y_m, "z": 0.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
        },
        "column_count": width,
        "cell_size": {"x": g.resolution_m, "y": g.resolution_m},
        "row_stride": u64::from(width) * u64::from(cell_stride),
        "cell_stride": cell_stride,
        "fields": fields
            .iter()
            .map(|&(name, offset, ty)| json!({"name": name, "offset": offset, "type": ty}))
            .collect::<Vec<_>>(),
        "data": base64(&data),
    })
}

fn raw_image(
    ts: &Value,
    width: u32,
    height: u32,
    encoding: &str,
    bytes_per_pixel: u32,
    data: Vec<u8>,
) -> Value {
    json!({
        "timestamp": ts,
        "frame_id": CAMERA_FRAME,
        "width": width,
        "height": height,
        "encoding": encoding,
        "step": u64::from(width) * u64::from(bytes_per_pixel),
        "data": base64(&data),
    })
}

/// A plain JSON message: the payload's wire fields (without padding fields) plus the time,
/// the frame and the sequence number.
fn plain(ts: &Value, header: &SampleHeader, payload: Value) -> Value {
    let mut payload = strip_reserved(payload);
    if let Value::Object(map) = &mut payload {
        map.insert("timestamp".into(), ts.clone());
        map.insert("frame_id".into(), MAP_FRAME.into());
        map.insert("frame".into(), header.frame.into());
        map.insert("sequence".into(), header.sequence.into());
    }
    payload
}

fn strip_reserved(value: Value) -> Value {
    match value {
        Value::Object(map) => Value::Object(
            map.into_iter()
                .filter(|(k, _)| !k.starts_with('_'))
                .map(|(k, v)| (k, strip_reserved(v)))
                .collect(),
        ),
        Value::Array(items) => Value::Array(items.into_iter().map(strip_reserved).collect()),
        other => other,
    }
}

/// Standard base64 (RFC 4648, with padding), as JSON schemas' `contentEncoding: base64` means.
pub fn base64(bytes: &[u8]) -> String {
    use base64::Engine;
    base64::engine::general_purpose::STANDARD.encode(bytes)
}

// ---- schemas ----

fn time_schema() -> Value {
    json!({
        "type": "object",
        "title": "time",
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
        },
        "required": ["sec", "nsec"],
    })
}

fn xyz() -> Value {
    json!({
        "type": "object",
        "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}},
    })
}

fn pose_schema() -> Value {
    json!({
        "title": "foxglove.Pose",
        "type": "object",
        "properties": {
            "position": xyz(),
            "orientation": {
                "type": "object",
                "properties": {
                    "x": {"type": "number"}, "y": {"type": "number"},
                    "z": {"type": "number"}, "w": {"type": "number"},
                },
            },
        },
    })
}

fn base64_schema(description: &str) -> Value {
    json!({"type": "string", "contentEncoding": "base64", "description": description})
}

/// The `foxglove.Grid` schema (the fields sarex fills).
fn grid_schema() -> Value {
    let numeric = json!({
        "description": "foxglove.NumericType: 1 UINT8, 2 INT8, 3 UINT16, 4 INT16, 5 UINT32, 6 INT32, 7 FLOAT32, 8 FLOAT64",
        "type": "integer", "minimum": 0, "maximum": 8,
    });
    json!({
        "title": "foxglove.Grid",
        "description": "A 2-D grid over the map: rows along +y from the pose, cells along +x",
        "type": "object",
        "properties": {
            "timestamp": time_schema(),
            "frame_id": {"type": "string"},
            "pose": pose_schema(),
            "column_count": {"type": "integer", "minimum": 0},
            "cell_size": {
                "type": "object",
                "properties": {"x": {"type": "number"}, "y": {"type": "number"}},
            },
            "row_stride": {"type": "integer", "minimum": 0, "description": "bytes from one row to the next"},
            "cell_stride": {"type": "integer", "minimum": 0, "description": "bytes from one cell to the next"},
            "fields": {
                "type": "array",
                "items": {
                    "title": "foxglove.PackedElementField",
                    "type": "object",
                    "properties": {
                        "name": {"type": "string"},
                        "offset": {"type": "integer", "minimum": 0},
                        "type": numeric,
                    },
                },
            },
            "data": base64_schema("cells, row after row, little-endian"),
        },
        "required": ["timestamp", "frame_id", "pose", "column_count", "cell_size", "row_stride", "cell_stride", "fields", "data"],
    })
}

/// The `foxglove.RawImage` schema.
fn raw_image_schema() -> Value {
    json!({
        "title": "foxglove.RawImage",
        "description": "An uncompressed image",
        "type": "object",
        "properties": {
            "timestamp": time_schema(),
            "frame_id": {"type": "string"},
            "width": {"type": "integer", "minimum": 0},
            "height": {"type": "integer", "minimum": 0},
            "encoding": {"type": "string", "description": "16UC1 (depth in mm, class ids) or mono8"},
            "step": {"type": "integer", "minimum": 0, "description": "bytes per row"},
            "data": base64_schema("pixels, row after row, little-endian"),
        },
        "required": ["timestamp", "frame_id", "width", "height", "encoding", "step", "data"],
    })
}

fn pose_in_frame_schema() -> Value {
    json!({
        "title": "foxglove.PoseInFrame",
        "description": "The robot's pose in the map frame",
        "type": "object",
        "properties": {"timestamp": time_schema(), "frame_id": {"type": "string"}, "pose": pose_schema()},
        "required": ["timestamp", "frame_id", "pose"],
    })
}

/// The `foxglove.SceneUpdate` schema (the fields sarex fills; the primitive lists it leaves
/// empty are arrays of any items).
fn scene_update_schema() -> Value {
    let color = json!({
        "title": "foxglove.Color",
        "type": "object",
        "properties": {"r": {"type": "number"}, "g": {"type": "number"}, "b": {"type": "number"}, "a": {"type": "number"}},
    });
    let shape = |title: &str| {
        json!({
            "type": "array",
            "items": {
                "title": title,
                "type": "object",
                "properties": {"pose": pose_schema(), "size": xyz(), "color": color},
                "required": ["pose", "size", "color"],
            },
        })
    };
    let text = json!({
        "type": "array",
        "items": {
            "title": "foxglove.TextPrimitive",
            "type": "object",
            "properties": {
                "pose": pose_schema(),
                "billboard": {"type": "boolean"},
                "font_size": {"type": "number"},
                "scale_invariant": {"type": "boolean"},
                "color": color,
                "text": {"type": "string"},
            },
            "required": ["pose", "billboard", "font_size", "scale_invariant", "color", "text"],
        },
    });
    let unused = json!({"type": "array", "description": "not used by sarex"});
    let key_value = json!({
        "type": "array",
        "items": {
            "title": "foxglove.KeyValuePair",
            "type": "object",
            "properties": {"key": {"type": "string"}, "value": {"type": "string"}},
        },
    });
    json!({
        "title": "foxglove.SceneUpdate",
        "description": "The simulated world's ground truth: objects (spheres, labelled with their class) and furniture (boxes)",
        "type": "object",
        "properties": {
            "deletions": unused,
            "entities": {
                "type": "array",
                "items": {
                    "title": "foxglove.SceneEntity",
                    "type": "object",
                    "properties": {
                        "timestamp": time_schema(),
                        "frame_id": {"type": "string"},
                        "id": {"type": "string"},
                        "lifetime": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
                        "frame_locked": {"type": "boolean"},
                        "metadata": key_value,
                        "arrows": unused,
                        "cubes": shape("foxglove.CubePrimitive"),
                        "spheres": shape("foxglove.SpherePrimitive"),
                        "cylinders": unused,
                        "lines": unused,
                        "triangles": unused,
                        "texts": text,
                        "models": unused,
                    },
                    "required": ["timestamp", "frame_id", "id", "lifetime", "frame_locked", "metadata", "arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"],
                },
            },
        },
        "required": ["deletions", "entities"],
    })
}

/// A plain JSON schema: the common fields plus `properties`.
fn plain_schema(title: &str, description: &str, properties: Value, required: &[&str]) -> Value {
    let mut props = json!({
        "timestamp": time_schema(),
        "frame_id": {"type": "string"},
        "frame": {"type": "integer", "minimum": 0, "description": "the sensor frame the sample derives from"},
        "sequence": {"type": "integer", "minimum": 0, "description": "the sample's sequence number on its topic"},
    });
    if let (Value::Object(all), Value::Object(more)) = (&mut props, properties) {
        all.extend(more);
    }
    let mut req = vec!["timestamp", "frame_id", "frame", "sequence"];
    req.extend_from_slice(required);
    json!({"title": title, "description": description, "type": "object", "properties": props, "required": req})
}

fn numbers() -> Value {
    json!({"type": "array", "items": {"type": "number"}})
}

fn integers() -> Value {
    json!({"type": "array", "items": {"type": "integer", "minimum": 0}})
}

fn point() -> Value {
    json!({"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3})
}

fn detections_schema() -> Value {
    let item = json!({
        "type": "object",
        "properties": {
            "class_id": {"type": "integer", "minimum": 0},
            "confidence": {"type": "number", "minimum": 0, "maximum": 1},
            "position_m": point(),
            "pixels": {"type": "integer", "minimum": 0},
        },
        "required": ["class_id", "confidence", "position_m", "pixels"],
    });
    plain_schema(
        "sarex.json.Detections",
        "The objects detected in one frame (positions in m, map frame)",
        json!({"items": {"type": "array", "items": item}}),
        &["items"],
    )
}

fn state_schema() -> Value {
    plain_schema(
        "sarex.json.SemanticState",
        "The semantic stage's fused view: per class confidence, position and neediness; concepts; search order; targets",
        json!({
            "concept_p": numbers(),
            "confidence": numbers(),
            "position_m": {"type": "array", "items": point()},
            "neediness": numbers(),
            "search_order": integers(),
            "targets": integers(),
            "found_frame": {
                "type": "array",
                "items": {"type": ["integer", "null"], "minimum": 0},
                "description": "frame at which each target was found, null if not yet",
            },
        }),
        &[
            "concept_p",
            "confidence",
            "position_m",
            "neediness",
            "search_order",
            "targets",
            "found_frame",
        ],
    )
}

fn targets_schema() -> Value {
    let item = json!({
        "type": "object",
        "properties": {
            "class_id": {"type": "integer", "minimum": 0},
            "value": {"type": "number"},
            "position_m": point(),
        },
        "required": ["class_id", "value", "position_m"],
    });
    plain_schema(
        "sarex.json.TargetEstimates",
        "Where each target most likely is (m, map frame) and its value there",
        json!({"items": {"type": "array", "items": item}}),
        &["items"],
    )
}

fn action_schema() -> Value {
    plain_schema(
        "sarex.json.ActionCommand",
        "The policy's command",
        json!({
            "action": {"type": "integer", "minimum": 0, "maximum": 3, "description": "0 forward (row − 1), 1 backward (row + 1), 2 left (col − 1), 3 right (col + 1)"},
            "status": {"type": "integer", "minimum": 0, "maximum": 2, "description": "0 moving, 1 done, 2 idle"},
            "num_targets": {"type": "integer", "minimum": 0},
            "expected_value": {"type": "number"},
            "targets": integers(),
            "sweeps": {"type": "integer", "minimum": 0},
        }),
        &[
            "action",
            "status",
            "num_targets",
            "expected_value",
            "targets",
            "sweeps",
        ],
    )
}

fn stats_schema() -> Value {
    let count = json!({"type": "integer", "minimum": 0});
    plain_schema(
        "sarex.json.StageStats",
        "A stage's counters over its last report period (times in ns)",
        json!({
            "stage": count, "state": count, "received": count, "published": count,
            "dropped": count, "malformed": count, "process_p50_ns": count, "process_p99_ns": count,
            "latency_p50_ns": count, "latency_p99_ns": count, "rate_hz": {"type": "number"},
        }),
        &[
            "stage",
            "state",
            "received",
            "published",
            "dropped",
            "malformed",
            "rate_hz",
        ],
    )
}

// ---- writing ----

/// Why a derived message could not be written.
#[derive(Debug, thiserror::Error)]
pub enum FoxgloveError {
    /// The source message does not decode.
    #[error(transparent)]
    Decode(#[from] CodecError),
    /// The derived message could not be written.
    #[error(transparent)]
    Write(#[from] WriteError),
}

struct Source {
    type_name: String,
    channels: Vec<u16>,
}

/// The derived channels of a set of source topics in one [`RecordingWriter`]: adds them, and
/// converts and writes each source message's derived messages. Sources are keyed by the
/// caller (a topic index in the recorder, an input channel id in `sarex export`).
#[derive(Default)]
pub struct FoxgloveChannels {
    sources: HashMap<usize, Source>,
    converter: Converter,
    schemas: HashMap<&'static str, u16>,
}

impl FoxgloveChannels {
    /// No source topics yet.
    pub fn new() -> FoxgloveChannels {
        FoxgloveChannels::default()
    }

    /// The converter (to seed its map geometry).
    pub fn converter_mut(&mut self) -> &mut Converter {
        &mut self.converter
    }

    /// Adds the derived channels of source `key`, topic `topic` of payload type `type_name`,
    /// to `writer`; returns how many (0 for a type without derived channels).
    pub fn add_source(
        &mut self,
        writer: &mut RecordingWriter,
        key: usize,
        topic: &str,
        type_name: &str,
    ) -> Result<usize, WriteError> {
        let mut channels = Vec::new();
        for derived in derived_channels(topic, type_name) {
            let schema = match self.schemas.get(derived.schema_name) {
                Some(&id) => id,
                None => {
                    let id =
                        writer.add_schema(derived.schema_name, SCHEMA_ENCODING, derived.schema.as_bytes())?;
                    self.schemas.insert(derived.schema_name, id);
                    id
                }
            };
            let metadata = [
                (DERIVED_FROM.to_owned(), topic.to_owned()),
                ("sarex.type".to_owned(), type_name.to_owned()),
            ]
            .into();
            channels.push(writer.add_channel(schema, &derived.topic, MESSAGE_ENCODING, &metadata)?);
        }
        let n = channels.len();
        if n > 0 {
            self.sources.insert(
                key,
                Source {
                    type_name: type_name.to_owned(),
                    channels,
                },
            );
        }
        Ok(n)
    }

    /// Decodes `data`, a sarex message of source `key`, and writes its derived messages with
    /// the source's sequence and times (`publish_time` is also their `timestamp`). A key
    /// without derived channels writes nothing.
    pub fn write(
        &mut self,
        writer: &mut RecordingWriter,
        key: usize,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<(), FoxgloveError> {
        let Some(source) = self.sources.get(&key) else {
            return Ok(());
        };
        let (header, decoded) = codec::decode(&source.type_name, data)?;
        let messages = self.converter.convert(&header, &decoded, publish_time);
        for (&channel, message) in source.channels.iter().zip(&messages) {
            let bytes = serde_json::to_vec(message).unwrap_or_default();
            writer.write_to_channel(channel, sequence, log_time, publish_time, &bytes)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use std::borrow::Cow;

    use sarex_ipc_types::{
        ActionCommand, CameraIntrinsics, Detection, NO_CLASS, RobotPose, StageStats, TargetEstimate,
    };

    use super::*;
    use crate::codec::{
        BasisWire, DepthWire, DetectionsWire, MapWire, SegmentationWire, StateWire, TargetsWire, TruthWire,
        ValueGridWire,
    };

    fn unbase64(text: &str) -> Vec<u8> {
        use base64::Engine;
        base64::engine::general_purpose::STANDARD
            .decode(text)
            .expect("base64")
    }

    /// Checks `message` against the shape of `schema`: every required property present, each
    /// present property of the schema's JSON type (recursively, through arrays), and a
    /// base64 string wherever the schema says so.
    fn check_shape(schema: &Value, message: &Value, path: &str) {
        if let Some(required) = schema["required"].as_array() {
            for r in required {
                let r = r.as_str().unwrap();
                assert!(message.get(r).is_some(), "{path}: `{r}` is required");
            }
        }
        let types: Vec<&str> = match &schema["type"] {
            Value::String(t) => vec![t.as_str()],
            Value::Array(ts) => ts.iter().filter_map(Value::as_str).collect(),
            _ => Vec::new(),
        };
        if !types.is_empty() {
            let ok = types.iter().any(|&t| match t {
                "object" => message.is_object(),
                "array" => message.is_array(),
                "string" => message.is_string(),
                "integer" => message.is_u64() || message.is_i64(),
                "number" => message.is_number(),
                "null" => message.is_null(),
                "boolean" => message.is_boolean(),
                _ => false,
            });
            assert!(ok, "{path}: {message} is not {types:?}");
        }
        if schema["contentEncoding"] == "base64" {
            unbase64(message.as_str().unwrap());
        }
        if let (Some(props), Some(obj)) = (schema["properties"].as_object(), message.as_object()) {
            for (k, sub) in props {
                if let Some(v) = obj.get(k) {
                    check_shape(sub, v, &format!("{path}.{k}"));
                }
            }
        }
        if let (Some(items), Some(arr)) = (schema.get("items"), message.as_array()) {
            for (i, v) in arr.iter().enumerate() {
                check_shape(items, v, &format!("{path}[{i}]"));
            }
        }
    }

    fn header() -> SampleHeader {
        SampleHeader {
            sequence: 3,
            frame: 9,
            ..SampleHeader::default()
        }
    }

    /// Converts `decoded` of `type_name` and checks each message against its channel's schema.
    fn convert_checked(c: &mut Converter, type_name: &str, decoded: &Decoded) -> Vec<Value> {
        let channels = derived_channels("s.o", type_name);
        let messages = c.convert(&header(), decoded, 1_700_000_000_123_456_789);
        assert_eq!(channels.len(), messages.len(), "{type_name}");
        assert!(!channels.is_empty(), "{type_name}");
        for (ch, m) in channels.iter().zip(&messages) {
            let schema: Value = serde_json::from_str(&ch.schema).unwrap();
            assert_eq!(schema["title"], ch.schema_name);
            check_shape(&schema, m, &ch.topic);
            // (a scene update is stamped per entity)
            let stamped = m.get("entities").map_or(m, |e| &e[0]);
            assert_eq!(
                stamped["timestamp"],
                json!({"sec": 1_700_000_000u64, "nsec": 123_456_789})
            );
        }
        messages
    }

    /// A Grid's data has `row_stride · rows` bytes and its fields fit inside a cell.
    fn check_grid(m: &Value, width: u64, height: u64, cell_bytes: u64) -> Vec<u8> {
        let data = unbase64(m["data"].as_str().unwrap());
        assert_eq!(m["column_count"], width);
        assert_eq!(m["cell_stride"], cell_bytes);
        assert_eq!(m["row_stride"], width * cell_bytes);
        assert_eq!(data.len() as u64, width * height * cell_bytes);
        for f in m["fields"].as_array().unwrap() {
            let size = match f["type"].as_u64().unwrap() {
                1 => 1,
                7 => 4,
                t => panic!("unexpected type {t}"),
            };
            assert!(f["offset"].as_u64().unwrap() + size <= cell_bytes, "{f}");
        }
        assert_eq!(m["frame_id"], MAP_FRAME);
        data
    }

    #[test]
    fn base64_matches_the_rfc_vectors() {
        for (plain, encoded) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(plain.as_bytes()), encoded);
            assert_eq!(unbase64(encoded), plain.as_bytes());
        }
        let all: Vec<u8> = (0..=255).collect();
        assert_eq!(unbase64(&base64(&all)), all);
    }

    #[test]
    fn grids_place_row_zero_at_the_map_corner_and_carry_every_field() {
        let mut c = Converter::new();
        let map = Decoded::Map(MapWire {
            width: 4,
            height: 3,
            resolution_m: 0.25,
            origin_x_m: -1.0,
            origin_y_m: 2.0,
            cells: Cow::Owned(vec![0, 1, 255, 0, 0, 0, 0, 0, 1, 1, 1, 1]),
        });
        let m = &convert_checked(&mut c, sarex_ipc_types::type_names::OCCUPANCY_MAP, &map)[0];
        let data = check_grid(m, 4, 3, 1);
        assert_eq!(data[2], 255);
        assert_eq!(m["pose"]["position"], json!({"x": -1.0, "y": 2.0, "z": 0.0}));
        assert_eq!(
            m["pose"]["orientation"],
            json!({"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0})
        );
        assert_eq!(m["cell_size"], json!({"x": 0.25, "y": 0.25}));
        // Cell (row 1, col 2) of the map is at x = −1 + 2.5 · 0.25, y = 2 + 1.5 · 0.25; in the
        // Grid it is byte row · row_stride + col · cell_stride, at pose + ((col + ½), (row + ½)) · size.
        let (row, col) = (1u64, 2u64);
        let offset = row * m["row_stride"].as_u64().unwrap() + col * m["cell_stride"].as_u64().unwrap();
        assert_eq!(offset, row * 4 + col, "row-major, as the map");

        // the basis takes the map's geometry; one FLOAT32 field per function
        let basis = Decoded::Basis(BasisWire {
            width: 4,
            height: 3,
            num_values: 2,
            num_costmaps: 1,
            episode_done: 0,
            targets: Cow::Owned(vec![7, 12]),
            num_explore: 1,
            absent: Cow::Owned(vec![]),
            in_house: Cow::Owned(vec![1.0, 1.0]),
            blocked: Cow::Owned(vec![0; 12]),
            looked: Cow::Owned(vec![0; 12]),
            features: Cow::Owned((0..48).map(|i| i as f32).collect()),
        });
        let m = &convert_checked(&mut c, sarex_ipc_types::type_names::BASIS_MAPS, &basis)[0];
        let data = check_grid(m, 4, 3, 16);
        let names: Vec<&str> = m["fields"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| f["name"].as_str().unwrap())
            .collect();
        assert_eq!(names, ["value_7", "value_12", "explore", "clearance_0"]);
        assert_eq!(m["pose"]["position"]["x"], -1.0);
        // cell 5, function 2 (value 2 · 12 + 5) at 5 · 16 + 8
        assert_eq!(&data[88..92], &29f32.to_le_bytes());

        let values = Decoded::Values(ValueGridWire {
            width: 4,
            height: 3,
            values: Cow::Owned((0..12).map(|i| -(i as f32)).collect()),
            policy: Cow::Owned((0..12).map(|i| if i == 3 { 255 } else { i % 4 }).collect()),
        });
        let m = &convert_checked(&mut c, sarex_ipc_types::type_names::VALUE_GRID, &values)[0];
        let data = check_grid(m, 4, 3, 8);
        assert_eq!(&data[8 * 5..8 * 5 + 4], &(-5f32).to_le_bytes());
        assert_eq!(data[8 * 3 + 4], 255);
        assert_eq!(data[8 * 2 + 4], 2);
    }

    #[test]
    fn images_have_the_byte_length_of_their_encoding() {
        let mut c = Converter::new();
        let depth = Decoded::Depth(DepthWire {
            intrinsics: CameraIntrinsics {
                width: 5,
                height: 2,
                ..CameraIntrinsics::default()
            },
            pose: RobotPose::default(),
            depth_mm: Cow::Owned((0..10).map(|i| 1000 + i).collect()),
        });
        let m = &convert_checked(&mut c, sarex_ipc_types::type_names::DEPTH_FRAME, &depth)[0];
        assert_eq!(
            (m["encoding"].as_str(), m["step"].as_u64()),
            (Some("16UC1"), Some(10))
        );
        let data = unbase64(m["data"].as_str().unwrap());
        assert_eq!(data.len(), 5 * 2 * 2);
        assert_eq!(u16::from_le_bytes([data[2], data[3]]), 1001);

        let seg = Decoded::Segmentation(SegmentationWire {
            width: 3,
            height: 2,
            num_classes: 4,
            class_id: Cow::Owned(vec![0, 1, 2, 3, NO_CLASS, 1]),
            confidence: Cow::Owned(vec![10, 20, 30, 40, 50, 60]),
        });
        let m = convert_checked(&mut c, sarex_ipc_types::type_names::SEGMENTATION_FRAME, &seg);
        let ids = unbase64(m[0]["data"].as_str().unwrap());
        assert_eq!(ids.len(), 12);
        assert_eq!(u16::from_le_bytes([ids[8], ids[9]]), NO_CLASS);
        assert_eq!(
            (m[1]["encoding"].as_str(), m[1]["step"].as_u64()),
            (Some("mono8"), Some(3))
        );
        assert_eq!(unbase64(m[1]["data"].as_str().unwrap()), [10, 20, 30, 40, 50, 60]);
        assert_eq!(m[0]["frame_id"], CAMERA_FRAME);
    }

    #[test]
    fn plain_json_messages_match_their_schemas() {
        let mut c = Converter::new();
        let detections = Decoded::Detections(DetectionsWire {
            items: Cow::Owned(vec![Detection {
                class_id: 4,
                confidence: 0.5,
                position_m: [1.0, 2.0, 0.5],
                pixels: 30,
                ..Detection::default()
            }]),
        });
        let m = &convert_checked(&mut c, sarex_ipc_types::type_names::DETECTIONS, &detections)[0];
        assert_eq!(m["items"][0]["class_id"], 4);
        assert!(m["items"][0].get("_reserved").is_none());
        assert_eq!((m["frame"].as_u64(), m["sequence"].as_u64()), (Some(9), Some(3)));

        let state = Decoded::State(StateWire {
            concept_p: Cow::Owned(vec![0.5, 0.5]),
            confidence: Cow::Owned(vec![0.1, 0.9]),
            position_m: Cow::Owned(vec![[0.0; 3], [1.0, 1.0, 0.0]]),
            neediness: Cow::Owned(vec![0.4, -0.2]),
            search_order: Cow::Owned(vec![0]),
            targets: Cow::Owned(vec![0, 1]),
            found_frame: Cow::Owned(vec![u64::MAX, 4]),
        });
        let m = &convert_checked(&mut c, sarex_ipc_types::type_names::SEMANTIC_STATE, &state)[0];
        assert_eq!(m["found_frame"], json!([null, 4]));

        let targets = Decoded::Targets(TargetsWire {
            items: Cow::Owned(vec![TargetEstimate {
                class_id: 2,
                value: 0.7,
                position_m: [1.0, 0.0, 0.0],
                ..TargetEstimate::default()
            }]),
        });
        convert_checked(&mut c, sarex_ipc_types::type_names::TARGET_ESTIMATES, &targets);
        let action = Decoded::Action(ActionCommand {
            action: 2,
            expected_value: 1.5,
            ..ActionCommand::default()
        });
        let m = &convert_checked(&mut c, sarex_ipc_types::type_names::ACTION_COMMAND, &action)[0];
        assert_eq!(m["action"], 2);
        convert_checked(
            &mut c,
            sarex_ipc_types::type_names::STAGE_STATS,
            &Decoded::Stats(StageStats::default()),
        );

        let pose = Decoded::Pose(RobotPose {
            x_m: 1.0,
            y_m: 2.0,
            yaw_rad: std::f64::consts::FRAC_PI_2,
            ..RobotPose::default()
        });
        let m = &convert_checked(&mut c, sarex_ipc_types::type_names::ROBOT_POSE, &pose)[0];
        let q = &m["pose"]["orientation"];
        // a quarter turn about +z
        assert!((q["z"].as_f64().unwrap() - 0.5f64.sqrt()).abs() < 1e-12);
        assert!((q["w"].as_f64().unwrap() - 0.5f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn the_world_truth_is_a_scene_with_a_labelled_sphere_per_object() {
        use sarex_ipc_types::{TruthFurniture, TruthObject};
        let truth = Decoded::Truth(TruthWire {
            total_objects: 2,
            objects: Cow::Owned(vec![
                TruthObject {
                    class_id: 1,
                    position_m: [1.0, 2.0, 0.8],
                    ..TruthObject::default()
                },
                TruthObject {
                    class_id: 7,
                    position_m: [3.0, 0.5, 0.1],
                    ..TruthObject::default()
                },
            ]),
            total_furniture: 1,
            furniture: Cow::Owned(vec![TruthFurniture {
                class_id: 0,
                height_m: 0.75,
                min_m: [0.5, 1.5],
                max_m: [1.5, 2.5],
                ..TruthFurniture::default()
            }]),
            class_names: vec!["table".into(), "cup".into()],
        });
        let mut c = Converter::new();
        let m = &convert_checked(&mut c, sarex_ipc_types::type_names::WORLD_TRUTH, &truth)[0];
        let entity = &m["entities"][0];
        assert_eq!(entity["frame_id"], MAP_FRAME);
        let texts: Vec<&str> = entity["texts"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| t["text"].as_str().unwrap())
            .collect();
        // (class 7 is not named by the message: its id instead)
        assert_eq!(texts, ["cup", "class 7"]);
        assert_eq!(
            entity["spheres"][0]["pose"]["position"],
            json!({"x": 1.0, "y": 2.0, "z": 0.800000011920929})
        );
        let cube = &entity["cubes"][0];
        assert_eq!(cube["pose"]["position"], json!({"x": 1.0, "y": 2.0, "z": 0.375}));
        assert_eq!(cube["size"], json!({"x": 1.0, "y": 1.0, "z": 0.75}));
    }

    #[test]
    fn every_recordable_type_has_derived_channels() {
        for name in codec::TYPE_NAMES {
            let channels = derived_channels("stage.out", name);
            assert!(!channels.is_empty(), "{name}");
            assert_eq!(channels[0].topic, "stage.out/foxglove");
            for ch in &channels {
                let schema: Value = serde_json::from_str(&ch.schema).unwrap();
                assert_eq!(schema["type"], "object");
            }
        }
        assert!(derived_channels("x", "lab/Unknown/v1").is_empty());
    }
}

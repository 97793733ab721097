//! Pipeline files and `--set` overrides: the bundled `pipelines/*.toml`, mutated by lines
//! (deleted, duplicated, values replaced by extreme ones, lines inserted) and by bytes (bit
//! flips, non-UTF-8 bytes, cuts), read as `sarex check` reads them.
//!
//! - `load`/`parse` never panic;
//! - a refused file has at least one problem located inside the text, and no problem points
//!   past it;
//! - an accepted file's every built-in stage accepts what the launcher hands it
//!   ([`stage_accepts`]): nothing `check` accepts is refused by the stage.

use std::path::{Path, PathBuf};
use std::sync::LazyLock;

use proptest::prelude::*;
use sarex_fuzz::{apply_bytes, apply_lines, byte_edit, line_edit, value_text};
use sarex_pipeline::kinds::{self, KINDS};
use sarex_pipeline::resolve::{RunPlace, stage_launch};
use sarex_pipeline::{Diagnostics, ParamOverride, Pipeline};
use sarex_stage_runtime::process::StageLaunch;

/// The bundled pipeline files, with their text.
static FILES: LazyLock<Vec<(PathBuf, String)>> = LazyLock::new(|| {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../pipelines");
    let mut files: Vec<(PathBuf, String)> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .map(|p| {
            let text = std::fs::read_to_string(&p).unwrap();
            (p, text)
        })
        .collect();
    files.sort();
    assert!(files.len() >= 5, "the bundled pipeline files: {files:?}");
    files
});

/// Every key of the format and every parameter of a built-in kind (what inserted lines use).
static KEYS: LazyLock<&'static [&'static str]> = LazyLock::new(|| {
    let mut keys: Vec<&'static str> = sarex_pipeline::file_keys().collect();
    keys.extend(KINDS.iter().flat_map(|k| k.params.iter().map(|p| p.name)));
    Box::leak(keys.into_boxed_slice())
});

/// Lines a mutation may insert whole: tables, kinds, connections.
const LINES: &[&str] = &[
    "[pipeline]",
    "[stages]",
    "[stages.sensor]",
    "[stages.sensor.params]",
    "[stages.policy.params]",
    "[stages.valuemap.params]",
    "[stages.extra]",
    "[stages.extra.inputs]",
    "[stages.policy.inputs]",
    "kind = \"policy\"",
    "kind = \"sensor-bridge\"",
    "kind = \"custom\"",
    "binary = \"/bin/true\"",
    "outputs = { out = \"lab/Thing/v1\" }",
    "restart = \"always\"",
    "basis = \"sensor.depth\"",
    "action = { from = \"policy.action\", queue = 0 }",
    "state = \"semantic.state\"",
    "source = \"replay\"",
    "recording = \"../recordings/default.mcap\"",
    "detector = \"models/detector.json\"",
    "look_sectors = 0",
    "method = \"oracle\"",
    "method = \"greedy\"",
    "weights = \"models/household.json\"",
    "[[stages]]",
    "a.b.c = 1",
    "\"quoted key\" = 1",
];

/// Where a refused text puts its problems: at least one located inside the text, none past
/// its end.
fn check_located(diagnostics: &Diagnostics, len: usize) -> Result<(), TestCaseError> {
    prop_assert!(!diagnostics.is_empty());
    for p in diagnostics.problems() {
        if let Some(span) = p.span() {
            prop_assert!(
                span.start <= span.end && span.end <= len,
                "{:?} at {span:?} in a text of {len} bytes: {p}",
                p.kind()
            );
        }
    }
    let located = diagnostics
        .problems()
        .iter()
        .any(|p| p.location().is_some() && p.span().is_some_and(|s| s.end <= len));
    prop_assert!(
        located,
        "no problem is located in the text: {}",
        diagnostics.render(false)
    );
    Ok(())
}

/// Why a stage refuses the configuration it is handed.
#[derive(Debug)]
pub enum Refusal {
    /// A parameter outside its kind's limits, or not of its `Params` type, or refused by the
    /// stage's algorithm struct: what `sarex check` should have refused.
    Limits(String),
    /// A file a path parameter names does not hold what the stage reads there (a detection
    /// model as `model`, ...). `sarex check` requires only a readable file there (its
    /// documented behaviour, pipeline/src/lib.rs), so this is not counted against it.
    FileContent,
}

/// What a built-in stage does with the configuration the launcher writes for it before it
/// opens any port: the limits of its kind ([`kinds::KindSpec::check_values`], what
/// `sarex_stage_runtime::process::run` applies), its `Params`, then its algorithm struct as
/// its `run` builds it (models and weights read). The replay source opens its recording
/// with a runtime, so it is checked up to its `Params`.
pub fn stage_accepts(launch: &StageLaunch) -> Result<(), Refusal> {
    let config = &launch.config;
    let limits = |e: &dyn std::fmt::Display| Refusal::Limits(e.to_string());
    let content = |_: &dyn std::fmt::Display| Refusal::FileContent;
    let kind = kinds::kind(&launch.kind).ok_or_else(|| limits(&"not a built-in kind"))?;
    kind.check_values(&config.name, &config.params)
        .map_err(|e| limits(&e))?;
    match kind.name {
        "sensor-bridge" => {
            use sarex_sensor_bridge::bridge::{Params, Simulation, Source};
            let params: Params = config.params().map_err(|e| limits(&e))?;
            if params.source == Source::Sim {
                Simulation::new(&params, config.seed).map_err(|e| limits(&e))?;
            }
        }
        "segmentation-adapter" => {
            let _: sarex_seg_adapter::Params = config.params().map_err(|e| limits(&e))?;
        }
        "semantic" => {
            use sarex_semantic_stage::{Fusion, Params, load_model};
            let params: Params = config.params().map_err(|e| limits(&e))?;
            let model = load_model(&config.resolve(&params.model)).map_err(|e| content(&e))?;
            Fusion::new(model, params.tau, params.targets).map_err(|e| limits(&e))?;
        }
        "valuemap" => {
            use sarex_valuemap_stage::{Params, ValueMapper, load_detector};
            let params: Params = config.params().map_err(|e| limits(&e))?;
            let model =
                sarex_semantic_stage::load_model(&config.resolve(&params.model)).map_err(|e| content(&e))?;
            let detector = load_detector(config, &params).map_err(|e| content(&e))?;
            ValueMapper::new(model, params, detector).map_err(|e| limits(&e))?;
        }
        "policy" => {
            use sarex_policy_stage::{Method, Params, Policy, Truth, Weights};
            let params: Params = config.params().map_err(|e| limits(&e))?;
            let weights = match &params.weights {
                Some(path) if params.method.needs_weights() => {
                    let path = config.resolve(path);
                    let json = std::fs::read_to_string(&path).map_err(|e| content(&e))?;
                    Some(Weights::from_json(&json).map_err(|e| content(&e))?)
                }
                _ => None,
            };
            Policy::new(&params, weights, config.seed).map_err(|e| limits(&e))?;
            if params.method == Method::Oracle {
                let view = sarex_core::search::visibility::ViewModel::default();
                Truth::household(&params, config.seed, view, 35f64.to_radians()).map_err(|e| limits(&e))?;
            }
        }
        other => return Err(limits(&format!("no check for the kind `{other}`"))),
    }
    Ok(())
}

/// The launch of every built-in stage of `pipeline` passes [`stage_accepts`].
fn stages_accept(pipeline: &Pipeline) -> Result<(), TestCaseError> {
    let run = RunPlace {
        prefix: "sxf_".into(),
        run_dir: std::env::temp_dir().join("sarex-fuzz-unused"),
        seed: 1,
        max_steps: 10,
    };
    for stage in &pipeline.stages {
        if stage.spec.is_none() {
            continue; // a custom kind: free-form parameters
        }
        let launch = stage_launch(pipeline, stage, &run);
        match stage_accepts(&launch) {
            Ok(()) | Err(Refusal::FileContent) => {}
            Err(Refusal::Limits(why)) => {
                return Err(TestCaseError::fail(format!(
                    "`sarex check` accepts stage `{}` ({}), the stage refuses it: {why}\nparams: {:?}",
                    stage.name, stage.kind, stage.params
                )));
            }
        }
    }
    Ok(())
}

/// Reads `bytes` as the pipeline file `path` and checks the outcome: through `parse` when
/// they are UTF-8, else through `load` of a file in `dir` (the bytes `sarex check` reads).
pub fn check_file(path: &Path, bytes: &[u8], dir: &Path) -> Result<(), TestCaseError> {
    let (result, len) = match std::str::from_utf8(bytes) {
        Ok(text) => (sarex_pipeline::parse(text, path), text.len()),
        Err(_) => {
            let file = dir.join("mutated.toml");
            std::fs::write(&file, bytes).unwrap();
            let lossy = String::from_utf8_lossy(bytes).len();
            (sarex_pipeline::load(&file), lossy)
        }
    };
    match result {
        Err(diagnostics) => check_located(&diagnostics, len),
        Ok(pipeline) => stages_accept(&pipeline),
    }
}

/// Files a path parameter may name, relative to `pipelines/`.
const PATHS: &[&str] = &[
    "models/household.json",
    "models/detector.json",
    "models/weights-lfd.json",
    "models/weights-maxent.json",
    "../recordings/default.mcap",
    "models",
    "/dev/null",
    "no/such/file.json",
];

/// A value for a parameter of type `ty`, at or near its limits: `pick` chooses which, `r`
/// (in [0, 1)) places a value inside the range.
fn typed_value(ty: kinds::ParamType, pick: usize, r: f64) -> String {
    use kinds::ParamType;
    let float = |range: kinds::FloatRange, pick: usize| -> f64 {
        let max = if range.max.is_finite() { range.max } else { 1e308 };
        match pick % 8 {
            0 => range.min,
            1 => max,
            2 => range.min + f64::from_bits(1), // just above the lower end (5e-324 above 0)
            3 => max - max * 1e-15,
            4 => range.min - 1e-9,
            5 => max * (1.0 + 1e-12) + 1e-9,
            _ => range.min + (max - range.min) * r,
        }
    };
    match ty {
        ParamType::Enum(allowed) => match pick % (allowed.len() + 1) {
            i if i < allowed.len() => format!("{:?}", allowed[i]),
            _ => "\"other\"".to_owned(),
        },
        ParamType::Integer { min, max } => match pick % 6 {
            0 => min.to_string(),
            1 => max.to_string(),
            2 => min.saturating_sub(1).to_string(),
            3 => max.saturating_add(1).to_string(),
            4 => format!("{}.0", min),
            _ => (min + ((max - min) as f64 * r) as i64).to_string(),
        },
        ParamType::Float(range) => format!("{:?}", float(range, pick)),
        ParamType::FloatArray {
            range,
            min_len,
            max_len,
        } => {
            let len = match pick % 4 {
                0 => min_len,
                1 => max_len,
                2 => max_len + 1,
                _ => min_len.saturating_sub(1),
            };
            let items: Vec<String> = (0..len)
                .map(|i| format!("{:?}", float(range, pick / 4 + i)))
                .collect();
            format!("[{}]", items.join(", "))
        }
        ParamType::Bool => ["true", "false", "1"][pick % 3].to_owned(),
        ParamType::StringArray => ["[]", "[\"sensor.depth\"]", "[1]"][pick % 3].to_owned(),
        ParamType::String => ["\"/camera/depth\"", "\"\"", "2"][pick % 3].to_owned(),
        ParamType::Path { .. } => format!("{:?}", PATHS[pick % PATHS.len()]),
    }
}

/// One parameter set at or near its limits: `(stage of the default file, key, value)`;
/// most keys are the stage kind's, some are not.
fn typed_set() -> impl Strategy<Value = (String, String, String)> {
    (
        any::<proptest::sample::Index>(),
        any::<proptest::sample::Index>(),
        0usize..1000,
        0.0..1.0f64,
        0u8..10,
    )
        .prop_map(|(stage, key, pick, r, wild)| {
            let stage = &DEFAULT.stages[stage.index(DEFAULT.stages.len())];
            let spec = stage.spec.expect("the default file's stages are built in");
            let param = &spec.params[key.index(spec.params.len())];
            let value = match wild {
                0 => sarex_fuzz::EXTREME_VALUES[pick % sarex_fuzz::EXTREME_VALUES.len()].to_owned(),
                _ => typed_value(param.ty, pick, r),
            };
            (stage.name.clone(), param.name.to_owned(), value)
        })
}

/// `text` with `key = value` in `[stages.STAGE.params]`: the key's line replaced, or added
/// after the table's header (the text as it was when it has no such table).
fn set_param(text: &str, stage: &str, key: &str, value: &str) -> String {
    let header = format!("[stages.{stage}.params]\n");
    let Some(start) = text.find(&header).map(|at| at + header.len()) else {
        return text.to_owned();
    };
    let end = text[start..].find("\n[").map_or(text.len(), |at| start + at + 1);
    let line = format!("{key} = {value}\n");
    let prefix = format!("{key} = ");
    let mut at = start;
    for l in text[start..end].split_inclusive('\n') {
        if l.starts_with(&prefix) {
            return format!("{}{line}{}", &text[..at], &text[at + l.len()..]);
        }
        at += l.len();
    }
    format!("{}{line}{}", &text[..start], &text[start..])
}

/// A `--set` argument: mostly a parameter of a stage of the default file at or near its
/// limits; else any stage, key and value (an extreme one, or not TOML at all).
fn override_text() -> impl Strategy<Value = String> {
    let stage = prop_oneof![
        6 => proptest::sample::select(&["sensor", "adapter", "semantic", "valuemap", "policy"][..])
            .prop_map(str::to_owned),
        1 => "\\PC{0,8}",
    ];
    let key = prop_oneof![
        6 => proptest::sample::select(*KEYS).prop_map(str::to_owned),
        1 => "\\PC{0,8}",
    ];
    let value = prop_oneof![4 => value_text(), 1 => "\\PC{0,16}"];
    let sep = proptest::sample::select(&["=", " = ", "==", ""][..]);
    let wild = (stage, key, sep, value).prop_map(|(s, k, sep, v)| format!("{s}.{k}{sep}{v}"));
    prop_oneof![
        3 => typed_set().prop_map(|(s, k, v)| format!("{s}.{k}={v}")),
        1 => wild,
    ]
}

static DEFAULT: LazyLock<Pipeline> = LazyLock::new(|| {
    let path = FILES.iter().find(|(p, _)| p.ends_with("default.toml")).unwrap();
    sarex_pipeline::load(&path.0).unwrap()
});

proptest! {
    #![proptest_config(sarex_fuzz::config(1000))]

    /// `sarex check` of a mutated bundled file.
    #[test]
    fn mutated_pipeline_files_are_refused_with_a_place_or_run_as_checked(
        file in any::<proptest::sample::Index>(),
        sets in proptest::collection::vec(typed_set(), 0..4),
        lines in proptest::collection::vec(line_edit(*KEYS, LINES), 0..4),
        bytes in proptest::collection::vec(byte_edit(12), 0..2),
    ) {
        let (path, text) = &FILES[file.index(FILES.len())];
        let text = sets.iter().fold(text.clone(), |t, (stage, key, value)| set_param(&t, stage, key, value));
        let mut edited = apply_lines(&text, &lines).into_bytes();
        apply_bytes(&mut edited, &bytes);
        let dir = tempfile::tempdir().unwrap();
        check_file(path, &edited, dir.path())?;
    }

    /// `sarex run --set stage.key=value ...` over the default file: parsed or refused, then
    /// checked; what is accepted, the stage accepts too.
    #[test]
    fn overrides_are_refused_with_a_reason_or_accepted_by_the_stage(
        sets in proptest::collection::vec(override_text(), 1..4),
    ) {
        let mut parsed = Vec::new();
        for text in &sets {
            match ParamOverride::parse(text) {
                Ok(o) => parsed.push(o),
                Err(why) => prop_assert!(why.contains("expected stage.key=value"), "{text}: {why}"),
            }
        }
        match DEFAULT.with_overrides(&parsed) {
            Ok(resolved) => stages_accept(&resolved)?,
            Err(diagnostics) => {
                prop_assert!(!diagnostics.is_empty());
                let shown = diagnostics.render(false);
                prop_assert!(shown.contains("--set "), "{shown}");
            }
        }
    }
}

/// Found by the pipeline fuzz target: `check` accepted a value map with a detection model
/// and `look_sectors = 0`, which the stage refused at start (`ValueMapper::new`). The rule
/// across the two is now the kind's (`KindSpec::together`): the file and `--set` refuse it,
/// naming `look_sectors`, and the stage's own check says the same.
#[test]
fn a_detector_with_no_look_sectors_is_refused_by_check_and_by_set() {
    let set = ParamOverride::parse("valuemap.look_sectors=0").unwrap();
    let refused = DEFAULT.with_overrides(&[set]).expect_err("--set refuses it");
    let shown = refused.render(false);
    assert!(
        shown.contains("--set valuemap.look_sectors") && shown.contains("needs look_sectors ≥ 1"),
        "{shown}"
    );
    let (path, text) = FILES.iter().find(|(p, _)| p.ends_with("default.toml")).unwrap();
    let bad = text.replace("look_sectors = 8", "look_sectors = 0");
    assert_ne!(&bad, text, "the default file sets look_sectors = 8");
    let refused = sarex_pipeline::parse(&bad, path).expect_err("check refuses it");
    let problem = &refused.problems()[0];
    let line = bad
        .lines()
        .position(|l| l.starts_with("look_sectors = 0"))
        .unwrap()
        + 1;
    assert_eq!(problem.location().map(|l| l.line), Some(line), "{problem:?}");
    let spec = kinds::kind("valuemap").unwrap();
    let mut params = DEFAULT.stage("valuemap").unwrap().params.clone();
    params.insert("look_sectors".into(), toml::Value::Integer(0));
    let said = spec
        .check_values("valuemap", &params)
        .expect_err("the stage refuses it");
    assert!(said.contains("`look_sectors`"), "{said}");
}

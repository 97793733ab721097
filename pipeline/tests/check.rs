//! `load`: the typed pipeline of a valid file, and every kind of problem, located.

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};

use sarex_pipeline::{Diagnostics, Location, Pipeline, Problem, ProblemKind, Restart};

/// A valid pipeline with all five built-in kinds; the tests below change single lines of it,
/// so the line numbers in their assertions are the ones shown here.
const VALID: &str = r#"[pipeline]
name = "test"
description = "all five kinds"
max_steps = 50
wall_time_s = 30
seed = 7

[stages.sensor]
kind = "sensor-bridge"
restart = "never"
[stages.sensor.params]
source = "sim"
clock = "lockstep"
image_width = 64
[stages.sensor.inputs]
action = "policy.action"

[stages.segmentation]
kind = "segmentation-adapter"
[stages.segmentation.inputs]
depth = "sensor.depth"
segmentation = "sensor.segmentation"

[stages.semantic]
kind = "semantic"
restart = "on-failure"
[stages.semantic.params]
model = "model.json"
tau = 1
[stages.semantic.inputs]
detections = "segmentation.detections"

[stages.valuemap]
kind = "valuemap"
[stages.valuemap.params]
model = "model.json"
radii_m = [0.25, 1]
[stages.valuemap.inputs]
state = "semantic.state"
map = "sensor.map"
depth = { from = "sensor.depth", queue = 2 }

[stages.policy]
kind = "policy"
restart = "always"
max_restarts = 5
backoff_ms = 50
[stages.policy.params]
method = "lfd"
weights = "weights.json"
gamma = 0.9
[stages.policy.inputs]
basis = "valuemap.basis"
pose = "sensor.pose"
"#;

/// A directory with `model.json`, `weights.json` and an executable `stage.bin`.
struct Dir {
    dir: tempfile::TempDir,
}

impl Dir {
    fn new() -> Dir {
        let dir = tempfile::tempdir().expect("temporary directory");
        std::fs::write(dir.path().join("model.json"), "{}").unwrap();
        std::fs::write(dir.path().join("weights.json"), "{}").unwrap();
        let exe = dir.path().join("stage.bin");
        std::fs::write(&exe, "").unwrap();
        std::fs::set_permissions(&exe, std::fs::Permissions::from_mode(0o755)).unwrap();
        Dir { dir }
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    fn write(&self, name: &str, text: &str) -> PathBuf {
        let path = self.path(name);
        std::fs::write(&path, text).unwrap();
        path
    }
}

/// VALID with whole lines replaced (each `old` must be exactly one line of it).
fn edit(changes: &[(&str, &str)]) -> String {
    let mut lines: Vec<String> = VALID.lines().map(str::to_owned).collect();
    for (old, new) in changes {
        let hits: Vec<usize> = (0..lines.len()).filter(|&i| lines[i] == *old).collect();
        assert_eq!(hits.len(), 1, "`{old}` is not exactly one line of VALID");
        lines[hits[0]] = (*new).to_owned();
    }
    lines.join("\n") + "\n"
}

fn load_text(dir: &Dir, text: &str) -> Result<Pipeline, Diagnostics> {
    sarex_pipeline::load(dir.write("p.toml", text))
}

fn problems(text: &str) -> Vec<Problem> {
    let dir = Dir::new();
    match load_text(&dir, text) {
        Ok(_) => Vec::new(),
        Err(d) => d.problems().to_vec(),
    }
}

/// The one problem of `text`; asserts its kind and line:column.
fn only_problem(text: &str, kind: ProblemKind, line: usize, column: usize) -> Problem {
    let found = problems(text);
    let shown: Vec<String> = found.iter().map(|p| format!("{:?}: {p}", p.kind())).collect();
    assert_eq!(found.len(), 1, "expected one problem, got {shown:#?}");
    let problem = found.into_iter().next().unwrap();
    assert_eq!(problem.kind(), kind, "{problem}");
    assert_eq!(problem.location(), Some(Location { line, column }), "{problem}");
    problem
}

fn hint(problem: &Problem) -> &str {
    problem.hint().unwrap_or("")
}

#[test]
fn a_valid_file_loads_as_the_typed_pipeline() {
    let dir = Dir::new();
    let pipeline = load_text(&dir, VALID).unwrap_or_else(|d| panic!("{d}"));
    assert_eq!(pipeline.name, "test");
    assert_eq!(pipeline.description.as_deref(), Some("all five kinds"));
    assert_eq!(
        (pipeline.max_steps, pipeline.wall_time_s, pipeline.seed),
        (50, 30.0, 7)
    );
    assert!(pipeline.path.is_absolute());
    let names: Vec<&str> = pipeline.stages.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(
        names,
        ["sensor", "segmentation", "semantic", "valuemap", "policy"],
        "file order"
    );
    for (i, stage) in pipeline.stages.iter().enumerate() {
        assert_eq!(stage.index, i);
        assert_eq!(pipeline.stage(&stage.name).map(|s| s.index), Some(i));
        assert!(!stage.is_custom());
        assert_eq!(stage.outputs.last().map(|o| o.name.as_str()), Some("stats"));
    }
    assert!(pipeline.stage("nope").is_none());
    assert_eq!(pipeline.source().map(|s| s.name.as_str()), Some("sensor"));

    let semantic = pipeline.stage("semantic").unwrap();
    assert_eq!(semantic.kind, "semantic");
    assert_eq!(semantic.restart.mode, Restart::OnFailure);
    assert_eq!(
        (semantic.restart.max_restarts, semantic.restart.backoff_ms),
        (3, 200),
        "defaults"
    );
    // a float given as an integer is stored as a float; a path is made absolute
    assert_eq!(semantic.params["tau"], toml::Value::Float(1.0));
    let model = semantic.params["model"].as_str().unwrap();
    assert_eq!(
        Path::new(model),
        std::fs::canonicalize(dir.path("model.json")).unwrap()
    );
    let valuemap = pipeline.stage("valuemap").unwrap();
    assert_eq!(
        valuemap.params["radii_m"],
        toml::Value::Array(vec![toml::Value::Float(0.25), toml::Value::Float(1.0)])
    );
    let depth = valuemap.input("depth").unwrap();
    assert_eq!(
        (depth.stage.as_str(), depth.stage_index, depth.output.as_str()),
        ("sensor", 0, "depth")
    );
    assert_eq!(depth.type_name, "sarex/DepthFrame/v1");
    assert_eq!(depth.queue, Some(2));
    assert_eq!(depth.service_name(), "sensor.depth");
    assert_eq!(valuemap.input("map").unwrap().queue, None);

    let policy = pipeline.stage("policy").unwrap();
    assert_eq!(policy.restart.mode, Restart::Always);
    assert_eq!((policy.restart.max_restarts, policy.restart.backoff_ms), (5, 50));
    assert_eq!(
        policy.output("action").unwrap().type_name,
        "sarex/ActionCommand/v1"
    );
    assert!(policy.binary.is_none());
    let sensor = pipeline.stage("sensor").unwrap();
    assert_eq!(sensor.input("action").unwrap().stage_index, 4);
    assert_eq!(sensor.restart.mode, Restart::Never);
}

#[test]
fn pipeline_budgets_default_when_omitted() {
    let text = edit(&[
        ("description = \"all five kinds\"", ""),
        ("max_steps = 50", ""),
        ("wall_time_s = 30", ""),
        ("seed = 7", ""),
    ]);
    let dir = Dir::new();
    let pipeline = load_text(&dir, &text).unwrap_or_else(|d| panic!("{d}"));
    assert_eq!(pipeline.description, None);
    assert_eq!(
        (pipeline.max_steps, pipeline.wall_time_s, pipeline.seed),
        (
            sarex_pipeline::DEFAULT_MAX_STEPS,
            sarex_pipeline::DEFAULT_WALL_TIME_S,
            sarex_pipeline::DEFAULT_SEED
        )
    );
}

#[test]
fn a_toml_syntax_error_is_located_by_the_parser() {
    let p = only_problem(
        &edit(&[("name = \"test\"", "name = \"test")]),
        ProblemKind::Syntax,
        2,
        13,
    );
    assert!(p.message().starts_with("TOML: "), "{p}");
}

#[test]
fn a_duplicate_key_or_table_is_reported_at_the_second_one() {
    let p = only_problem(
        &edit(&[("tau = 1", "model = \"model.json\"")]),
        ProblemKind::Duplicate,
        29,
        1,
    );
    assert!(p.message().contains("duplicate key `model`"), "{p}");
    // a table given twice: the parser also finds its keys again
    let found = problems(&edit(&[("[stages.valuemap]", "[stages.semantic]")]));
    let p = &found[0];
    assert_eq!(
        (p.kind(), p.location()),
        (ProblemKind::Duplicate, Some(Location { line: 33, column: 9 }))
    );
    assert_eq!(p.message(), "TOML: duplicate key `semantic`");
    assert!(
        found.iter().all(|p| p.kind() == ProblemKind::Duplicate),
        "{found:#?}"
    );
}

#[test]
fn unknown_keys_are_reported_at_every_level_with_did_you_mean() {
    let cases = [
        ("[pipeline]", "[pipelin]", 1, 2, "did you mean `pipeline`?"),
        ("seed = 7", "sede = 7", 6, 1, "did you mean `seed`?"),
        (
            "restart = \"on-failure\"",
            "restrat = \"on-failure\"",
            26,
            1,
            "did you mean `restart`?",
        ),
        ("gamma = 0.9", "gamme = 0.9", 51, 1, "did you mean `gamma`?"),
        (
            "depth = { from = \"sensor.depth\", queue = 2 }",
            "depth = { from = \"sensor.depth\", qeue = 2 }",
            41,
            34,
            "did you mean `queue`?",
        ),
    ];
    for (old, new, line, column, expected) in cases {
        let text = edit(&[(old, new)]);
        let found = problems(&text);
        let p = found
            .iter()
            .find(|p| p.kind() == ProblemKind::UnknownKey)
            .unwrap_or_else(|| panic!("no unknown key for `{new}`: {found:#?}"));
        assert_eq!(p.location(), Some(Location { line, column }), "{p}");
        assert_eq!(hint(p), expected, "{p}");
    }
    // The one-line form: what, where (file:line:column), the hint.
    let p = only_problem(
        &edit(&[("gamma = 0.9", "gamme = 0.9")]),
        ProblemKind::UnknownKey,
        51,
        1,
    );
    assert_eq!(
        p.to_string(),
        format!(
            "unknown key `gamme` in [stages.policy.params] at {}:51:1 (did you mean `gamma`?)",
            p.file()
        )
    );
    assert!(p.file().ends_with("p.toml"));
}

#[test]
fn values_of_the_wrong_type_name_the_expected_type() {
    let cases = [
        ("seed = 7", "seed = \"7\"", 6, 8, "expected integer, found string"),
        (
            "max_restarts = 5",
            "max_restarts = 1.5",
            46,
            16,
            "expected integer, found float",
        ),
        (
            "gamma = 0.9",
            "gamma = true",
            51,
            9,
            "expected float, found boolean",
        ),
        (
            "radii_m = [0.25, 1]",
            "radii_m = 0.5",
            37,
            11,
            "expected array of floats, found float",
        ),
        (
            "[stages.semantic.params]",
            "params = 3",
            27,
            10,
            "expected table, found integer",
        ),
        (
            "action = \"policy.action\"",
            "action = 3",
            16,
            10,
            "expected string \"stage.output\"",
        ),
    ];
    for (old, new, line, column, expected) in cases {
        let text = edit(&[(old, new)]);
        let found = problems(&text);
        let p = found
            .iter()
            .find(|p| p.kind() == ProblemKind::WrongType)
            .unwrap_or_else(|| panic!("no wrong type for `{new}`: {found:#?}"));
        assert_eq!(p.location(), Some(Location { line, column }), "{p}");
        assert!(p.message().contains(expected), "{p}");
    }
}

#[test]
fn an_unknown_kind_suggests_the_closest_built_in_one() {
    let p = only_problem(
        &edit(&[("kind = \"semantic\"", "kind = \"semantik\"")]),
        ProblemKind::UnknownKind,
        25,
        8,
    );
    assert!(hint(&p).starts_with("did you mean `semantic`?"), "{p}");
    let p = only_problem(
        &edit(&[("kind = \"semantic\"", "kind = \"banana\"")]),
        ProblemKind::UnknownKind,
        25,
        8,
    );
    assert!(
        hint(&p).contains("sensor-bridge, segmentation-adapter, semantic, valuemap, policy"),
        "{p}"
    );
}

#[test]
fn an_input_naming_an_unknown_stage_or_output_suggests_one() {
    let p = only_problem(
        &edit(&[("pose = \"sensor.pose\"", "pose = \"sensr.pose\"")]),
        ProblemKind::UnknownStage,
        54,
        8,
    );
    assert_eq!(hint(&p), "did you mean `sensor`?");
    let p = only_problem(
        &edit(&[("basis = \"valuemap.basis\"", "basis = \"valuemap.basiss\"")]),
        ProblemKind::UnknownOutput,
        53,
        9,
    );
    assert_eq!(hint(&p), "did you mean `basis`?");
    let p = only_problem(
        &edit(&[("basis = \"valuemap.basis\"", "basis = \"valuemap.zzz\"")]),
        ProblemKind::UnknownOutput,
        53,
        9,
    );
    assert_eq!(hint(&p), "its outputs: `basis`, `targets`, `stats`");
    let p = only_problem(
        &edit(&[("pose = \"sensor.pose\"", "pose = \"sensor\"")]),
        ProblemKind::InvalidValue,
        54,
        8,
    );
    assert!(p.message().contains("not of the form \"stage.output\""), "{p}");
}

#[test]
fn an_unknown_input_name_is_reported() {
    let found = problems(&edit(&[("pose = \"sensor.pose\"", "poze = \"sensor.pose\"")]));
    // `poze` is unknown, so `pose` is also not connected: both are reported
    assert_eq!(found.len(), 2, "{found:#?}");
    assert_eq!(found[0].kind(), ProblemKind::MissingInput);
    assert_eq!(found[0].location(), Some(Location { line: 52, column: 1 }));
    assert_eq!(found[1].kind(), ProblemKind::UnknownInput);
    assert_eq!(found[1].location(), Some(Location { line: 54, column: 1 }));
    assert_eq!(hint(&found[1]), "did you mean `pose`?");
}

#[test]
fn an_input_of_another_type_names_both_types() {
    let p = only_problem(
        &edit(&[("pose = \"sensor.pose\"", "pose = \"sensor.depth\"")]),
        ProblemKind::TypeMismatch,
        54,
        8,
    );
    assert_eq!(
        p.message(),
        "input `pose` in [stages.policy.inputs] expects sarex/RobotPose/v1 but `sensor.depth` publishes \
         sarex/DepthFrame/v1"
    );
}

#[test]
fn a_required_input_that_is_not_connected_is_reported_at_the_inputs_table() {
    let p = only_problem(
        &edit(&[("pose = \"sensor.pose\"", "")]),
        ProblemKind::MissingInput,
        52,
        1,
    );
    assert!(
        p.message()
            .contains("required input `pose` (sarex/RobotPose/v1) of stage `policy`"),
        "{p}"
    );
    assert_eq!(
        hint(&p),
        "e.g. `pose = \"sensor.pose\"` in [stages.policy.inputs]"
    );
    // an optional input may be left out
    assert!(problems(&edit(&[("depth = { from = \"sensor.depth\", queue = 2 }", "")])).is_empty());
    // without an inputs table, at the stage's header
    let text = edit(&[
        ("[stages.segmentation.inputs]", ""),
        ("depth = \"sensor.depth\"", ""),
        ("segmentation = \"sensor.segmentation\"", ""),
    ]);
    let found = problems(&text);
    assert_eq!(found.len(), 2, "{found:#?}");
    for p in &found {
        assert_eq!(p.kind(), ProblemKind::MissingInput);
        assert_eq!(p.location(), Some(Location { line: 18, column: 1 }));
    }
}

#[test]
fn a_stage_connected_to_itself_is_reported() {
    let p = only_problem(
        &edit(&[("pose = \"sensor.pose\"", "pose = \"policy.action\"")]),
        ProblemKind::SelfConnection,
        54,
        8,
    );
    assert!(
        p.message()
            .contains("connected to the stage itself (`policy.action`)"),
        "{p}"
    );
}

#[test]
fn model_weights_and_binary_paths_must_be_usable_files() {
    let p = only_problem(
        &edit(&[("weights = \"weights.json\"", "weights = \"nope.json\"")]),
        ProblemKind::BadPath,
        50,
        11,
    );
    assert!(
        p.message()
            .contains("`weights` file `nope.json` in [stages.policy.params] does not exist"),
        "{p}"
    );
    assert!(
        hint(&p).contains("relative paths are relative to the pipeline file's directory"),
        "{p}"
    );

    let dir = Dir::new();
    std::fs::create_dir(dir.path("models")).unwrap();
    // a directory is not a readable file
    let text = edit(&[("weights = \"weights.json\"", "weights = \"models\"")]);
    let d = load_text(&dir, &text).unwrap_err();
    assert_eq!(d.len(), 1, "{d}");
    let p = &d.problems()[0];
    assert_eq!(
        (p.kind(), p.location()),
        (ProblemKind::BadPath, Some(Location { line: 50, column: 11 }))
    );
    assert!(p.message().ends_with("is a directory, not a file"), "{p}");

    // a binary must exist and be executable; relative to the pipeline file
    std::fs::write(dir.path("plain.txt"), "").unwrap();
    let cases = [
        ("binary = \"stage.bin\"", None),
        ("binary = \"missing.bin\"", Some("does not exist")),
        ("binary = \"plain.txt\"", Some("is not executable")),
        ("binary = \"models\"", Some("is a directory")),
    ];
    for (line, expected) in cases {
        let text = edit(&[("restart = \"always\"", line)]);
        match (load_text(&dir, &text), expected) {
            (Ok(pipeline), None) => {
                let binary = pipeline.stage("policy").unwrap().binary.clone().unwrap();
                assert_eq!(binary, std::fs::canonicalize(dir.path("stage.bin")).unwrap());
            }
            (Err(d), Some(expected)) => {
                assert_eq!(d.len(), 1, "{d}");
                let p = &d.problems()[0];
                assert_eq!(
                    (p.kind(), p.location()),
                    (ProblemKind::BadPath, Some(Location { line: 45, column: 10 }))
                );
                assert!(p.message().contains(expected), "{p}");
            }
            (result, expected) => panic!("{line}: {:?}, expected {expected:?}", result.map(|p| p.name)),
        }
    }
}

#[test]
fn invalid_enum_values_list_the_allowed_set() {
    let cases = [
        (
            "restart = \"always\"",
            "restart = \"sometimes\"",
            45,
            11,
            "expected one of `never`, `on-failure`, `always`",
        ),
        (
            "restart = \"never\"",
            "restart = \"on_failure\"",
            10,
            11,
            "did you mean `on-failure`? expected one of `never`, `on-failure`, `always`",
        ),
        (
            "method = \"lfd\"",
            "method = \"irl\"",
            49,
            10,
            "expected one of `lfd`, `projection`, `maxent`, `greedy`, `frontier`, `random`, `oracle`",
        ),
        (
            "clock = \"lockstep\"",
            "clock = \"wallclock\"",
            13,
            9,
            "expected one of `lockstep`, `realtime`",
        ),
        (
            "source = \"sim\"",
            "source = \"camera\"",
            12,
            10,
            "expected one of `sim`, `replay`",
        ),
    ];
    for (old, new, line, column, expected) in cases {
        let p = only_problem(&edit(&[(old, new)]), ProblemKind::InvalidValue, line, column);
        assert_eq!(hint(&p), expected, "{p}");
    }
}

#[test]
fn numbers_out_of_range_give_the_allowed_range() {
    let cases = [
        (
            "max_restarts = 5",
            "max_restarts = 101",
            46,
            16,
            "allowed: 0 to 100",
        ),
        (
            "backoff_ms = 50",
            "backoff_ms = 6000",
            47,
            14,
            "allowed: 0 to 5000",
        ),
        ("backoff_ms = 50", "backoff_ms = -1", 47, 14, "allowed: 0 to 5000"),
        (
            "depth = { from = \"sensor.depth\", queue = 2 }",
            "depth = { from = \"sensor.depth\", queue = 0 }",
            41,
            42,
            "allowed: 1 to 256",
        ),
        (
            "image_width = 64",
            "image_width = 641",
            14,
            15,
            "allowed: 1 to 640",
        ),
        ("tau = 1", "tau = 1.5", 29, 7, "allowed: [0, 1]"),
        ("gamma = 0.9", "gamma = 1.0", 51, 9, "allowed: [0, 1)"),
        ("max_steps = 50", "max_steps = 0", 4, 13, "allowed: at least 1"),
        (
            "wall_time_s = 30",
            "wall_time_s = -2.5",
            5,
            15,
            "allowed: a finite number > 0",
        ),
        (
            "radii_m = [0.25, 1]",
            "radii_m = [0.25, 0.5, 1, 2]",
            37,
            11,
            "allowed: 1 to 3 elements",
        ),
    ];
    for (old, new, line, column, expected) in cases {
        let p = only_problem(&edit(&[(old, new)]), ProblemKind::OutOfRange, line, column);
        assert_eq!(hint(&p), expected, "{p}");
    }
}

#[test]
fn weights_are_required_unless_the_method_is_greedy() {
    let p = only_problem(
        &edit(&[("weights = \"weights.json\"", "")]),
        ProblemKind::MissingKey,
        48,
        1,
    );
    assert_eq!(p.message(), "missing `weights` in [stages.policy.params]");
    assert_eq!(
        hint(&p),
        "required unless method is one of \"greedy\", \"frontier\", \"random\", \"oracle\""
    );
    let p = only_problem(
        &edit(&[("weights = \"weights.json\"", ""), ("method = \"lfd\"", "")]),
        ProblemKind::MissingKey,
        48,
        1,
    );
    assert!(p.message().contains("`weights`"));
    assert!(
        problems(&edit(&[
            ("weights = \"weights.json\"", ""),
            ("method = \"lfd\"", "method = \"greedy\"")
        ]))
        .is_empty()
    );
}

#[test]
fn missing_required_keys_are_reported() {
    let p = only_problem(
        &edit(&[("kind = \"semantic\"", "")]),
        ProblemKind::MissingKey,
        24,
        1,
    );
    assert_eq!(p.message(), "missing `kind` in [stages.semantic]");
    let p = only_problem(&edit(&[("name = \"test\"", "")]), ProblemKind::MissingKey, 1, 1);
    assert_eq!(p.message(), "missing `name` in [pipeline]");
    let found = problems("");
    let kinds: Vec<ProblemKind> = found.iter().map(Problem::kind).collect();
    assert_eq!(
        kinds,
        [ProblemKind::MissingKey, ProblemKind::MissingKey],
        "{found:#?}"
    );
}

#[test]
fn every_problem_is_reported_in_file_order() {
    let text = edit(&[
        ("seed = 7", "seed = -1"),
        ("clock = \"lockstep\"", "clock = \"lockstep\"\nbogus = 1"),
        (
            "kind = \"segmentation-adapter\"",
            "kind = \"segmentation-adaptor\"",
        ),
        ("restart = \"on-failure\"", "restart = \"sometimes\""),
        ("tau = 1", "tau = \"high\""),
        ("map = \"sensor.map\"", "map = \"sensor.mapp\""),
        ("max_restarts = 5", "max_restarts = 500"),
        ("weights = \"weights.json\"", "weights = \"gone.json\""),
        ("basis = \"valuemap.basis\"", "basis = \"valuemap.targets\""),
        ("pose = \"sensor.pose\"", "pose = \"policy.stats\""),
    ]);
    let found = problems(&text);
    let got: Vec<(ProblemKind, usize)> = found
        .iter()
        .map(|p| (p.kind(), p.location().unwrap().line))
        .collect();
    // (one line was added after line 13, so later lines are one further down)
    assert_eq!(
        got,
        [
            (ProblemKind::OutOfRange, 6),
            (ProblemKind::UnknownKey, 14),
            (ProblemKind::UnknownKind, 20),
            (ProblemKind::InvalidValue, 27),
            (ProblemKind::WrongType, 30),
            (ProblemKind::UnknownOutput, 41),
            (ProblemKind::OutOfRange, 47),
            (ProblemKind::BadPath, 51),
            (ProblemKind::TypeMismatch, 54),
            (ProblemKind::SelfConnection, 55),
        ],
        "{found:#?}"
    );
}

#[test]
fn stage_names_must_be_usable_in_service_names() {
    let text = edit(&[
        ("[stages.segmentation]", "[stages.\"seg.mentation\"]"),
        (
            "[stages.segmentation.inputs]",
            "[stages.\"seg.mentation\".inputs]",
        ),
    ]);
    let found = problems(&text);
    let p = found
        .iter()
        .find(|p| p.kind() == ProblemKind::InvalidName)
        .expect("an invalid name");
    assert_eq!(p.location(), Some(Location { line: 18, column: 9 }));
    assert_eq!(p.message(), "invalid stage name `seg.mentation`");
}

const CUSTOM: &str = r#"[pipeline]
name = "custom"

[stages.detector]
kind = "my-detector"
binary = "stage.bin"
outputs = { detections = "sarex/Detections/v1", debug = "lab/DebugImage/v2" }
[stages.detector.params]
anything = { goes = [1, "two"] }
[stages.detector.inputs]
frames = "camera.frames"

[stages.camera]
kind = "my-camera"
binary = "stage.bin"
outputs = { frames = "lab/Frames/v1" }

[stages.semantic]
kind = "semantic"
[stages.semantic.inputs]
detections = "detector.detections"
"#;

#[test]
fn a_custom_stage_declares_its_outputs_and_is_type_checked_downstream() {
    let dir = Dir::new();
    let pipeline = load_text(&dir, CUSTOM).unwrap_or_else(|d| panic!("{d}"));
    let detector = pipeline.stage("detector").unwrap();
    assert!(detector.is_custom());
    assert_eq!(detector.kind, "my-detector");
    let outputs: Vec<(&str, &str)> = detector
        .outputs
        .iter()
        .map(|o| (o.name.as_str(), o.type_name.as_str()))
        .collect();
    assert_eq!(
        outputs,
        [
            ("detections", "sarex/Detections/v1"),
            ("debug", "lab/DebugImage/v2"),
            ("stats", "sarex/StageStats/v2")
        ]
    );
    assert_eq!(detector.input("frames").unwrap().type_name, "lab/Frames/v1");
    assert!(detector.params["anything"].is_table());
    assert!(pipeline.source().is_none());

    // a built-in stage reading a custom output checks its type
    let text = CUSTOM.replace(
        "detections = \"detector.detections\"",
        "detections = \"detector.debug\"",
    );
    let p = only_problem(&text, ProblemKind::TypeMismatch, 21, 14);
    assert!(
        p.message()
            .contains("expects sarex/Detections/v1 but `detector.debug` publishes lab/DebugImage/v2"),
        "{p}"
    );
    // a custom stage's inputs are checked to exist
    let text = CUSTOM.replace("frames = \"camera.frames\"", "frames = \"camera.frame\"");
    only_problem(&text, ProblemKind::UnknownOutput, 11, 10);
    // without outputs the kind is unknown
    let text = CUSTOM.replace("outputs = { frames = \"lab/Frames/v1\" }", "");
    let p = only_problem(&text, ProblemKind::UnknownKind, 14, 8);
    assert!(
        hint(&p).contains("a custom kind needs `binary` and `outputs`"),
        "{p}"
    );
    // `stats` is implicit; a type name has three parts
    let text = CUSTOM.replace("\"lab/Frames/v1\"", "\"lab/Frames/v1\", stats = \"lab/Stats/v1\"");
    only_problem(&text, ProblemKind::Duplicate, 16, 39);
    let text = CUSTOM.replace("\"lab/Frames/v1\"", "\"Frames\"");
    only_problem(&text, ProblemKind::InvalidValue, 16, 22);
    // a built-in kind has fixed outputs
    let text = CUSTOM.replace(
        "kind = \"semantic\"",
        "kind = \"semantic\"\noutputs = { x = \"a/B/v1\" }",
    );
    only_problem(&text, ProblemKind::UnknownKey, 20, 1);
}

#[test]
fn an_unreadable_file_is_one_problem_without_a_location() {
    let d = sarex_pipeline::load("/nonexistent/pipeline.toml").unwrap_err();
    assert_eq!(d.len(), 1);
    let p = &d.problems()[0];
    assert_eq!((p.kind(), p.location()), (ProblemKind::Io, None));
    assert!(p.to_string().starts_with("cannot read pipeline file: "), "{p}");
    assert!(p.to_string().contains("at /nonexistent/pipeline.toml"), "{p}");
}

#[test]
fn rendering_shows_the_source_line_the_label_and_the_location() {
    let dir = Dir::new();
    let d = load_text(&dir, &edit(&[("gamma = 0.9", "gamme = 0.9")])).unwrap_err();
    let rendered = d.render(false);
    assert!(rendered.contains("pipeline::unknown_key"), "{rendered}");
    assert!(rendered.contains("gamme = 0.9"), "{rendered}");
    assert!(rendered.contains("unknown key"), "{rendered}");
    assert!(rendered.contains("p.toml:51:1"), "{rendered}");
    assert!(rendered.contains("did you mean `gamma`?"), "{rendered}");
    // the one-line form is there whole, not wrapped
    assert!(rendered.contains(&d.problems()[0].to_string()), "{rendered}");
}

#[test]
fn the_repository_pipelines_have_no_problems_but_missing_model_files() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../pipelines");
    let mut checked = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        checked += 1;
        if let Err(d) = sarex_pipeline::load(&path) {
            // model and weights files are generated (`sarex learn ...`), not committed
            let other: Vec<String> = d
                .problems()
                .iter()
                .filter(|p| p.kind() != ProblemKind::BadPath)
                .map(|p| p.to_string())
                .collect();
            assert!(other.is_empty(), "{}: {other:#?}", path.display());
        }
    }
    assert!(checked > 0, "no pipelines in {}", dir.display());
}

#[test]
fn debug_delay_ms_is_a_stage_key_of_any_stage_checked_for_range_and_type() {
    let dir = Dir::new();
    let text = edit(&[(
        "restart = \"on-failure\"",
        "restart = \"on-failure\"\ndebug_delay_ms = 20",
    )]);
    let pipeline = load_text(&dir, &text).unwrap_or_else(|d| panic!("{d}"));
    let delays: Vec<(&str, u64)> = pipeline
        .stages
        .iter()
        .map(|s| (s.name.as_str(), s.debug_delay_ms))
        .collect();
    assert_eq!(
        delays,
        [
            ("sensor", 0),
            ("segmentation", 0),
            ("semantic", 20),
            ("valuemap", 0),
            ("policy", 0)
        ]
    );

    // (line 26 of VALID is semantic's `restart = "on-failure"`; the key goes on line 27)
    let out_of_range = edit(&[(
        "restart = \"on-failure\"",
        "restart = \"on-failure\"\ndebug_delay_ms = 10001",
    )]);
    let p = only_problem(&out_of_range, ProblemKind::OutOfRange, 27, 18);
    assert_eq!(hint(&p), "allowed: 0 to 10000", "{p}");
    let wrong_type = edit(&[(
        "restart = \"on-failure\"",
        "restart = \"on-failure\"\ndebug_delay_ms = \"20\"",
    )]);
    let found = problems(&wrong_type);
    assert_eq!(found.len(), 1, "{found:?}");
    assert!(found[0].to_string().contains("debug_delay_ms"), "{}", found[0]);
}

#[test]
fn a_file_that_is_not_utf8_is_located_at_its_first_bad_byte() {
    let dir = Dir::new();
    let path = dir.write("p.toml", "");
    std::fs::write(&path, b"[pipeline]\nname = \"x\xff\xfe\"\n").unwrap();
    let diagnostics = sarex_pipeline::load(&path).unwrap_err();
    let problems = diagnostics.problems();
    assert_eq!(problems.len(), 1);
    let problem = &problems[0];
    assert_eq!(problem.kind(), ProblemKind::Syntax);
    assert!(
        problem.message().contains("byte 20 is not valid UTF-8"),
        "{}",
        problem.message()
    );
    assert_eq!(problem.location(), Some(Location { line: 2, column: 10 }));
}

#[test]
fn more_stages_than_the_limit_are_refused_at_the_first_one_past_it() {
    let mut text = String::from("[pipeline]\nname = \"big\"\n");
    for i in 0..=sarex_pipeline::MAX_STAGES {
        text.push_str(&format!("[stages.s{i}]\nkind = \"semantic\"\n"));
    }
    let too_many: Vec<Problem> = problems(&text)
        .into_iter()
        .filter(|p| p.message().contains("more than a pipeline may have"))
        .collect();
    assert_eq!(too_many.len(), 1);
    let line = 3 + 2 * sarex_pipeline::MAX_STAGES; // the header's 2 lines, 2 per stage before it
    assert_eq!(too_many[0].location(), Some(Location { line, column: 9 }));
    // At the limit, no such problem.
    let at_limit: String = text
        .lines()
        .take(2 + 2 * sarex_pipeline::MAX_STAGES)
        .collect::<Vec<_>>()
        .join("\n");
    assert!(
        problems(&at_limit)
            .iter()
            .all(|p| !p.message().contains("more than a pipeline"))
    );
}

#[test]
fn past_fifty_problems_each_gets_one_line_with_its_location() {
    let mut text =
        String::from("[pipeline]\nname = \"x\"\n[stages.s]\nkind = \"semantic\"\n[stages.s.params]\n");
    for i in 0..120 {
        text.push_str(&format!("bogus_{i} = 1\n"));
    }
    let dir = Dir::new();
    let diagnostics = load_text(&dir, &text).unwrap_err();
    let unknown = diagnostics
        .problems()
        .iter()
        .filter(|p| p.message().starts_with("unknown key"))
        .count();
    assert_eq!(unknown, 120);
    let rendered = diagnostics.render(false);
    let excerpts = rendered.matches("╭─[").count();
    assert_eq!(excerpts, sarex_pipeline::diagnostics::EXCERPTS_SHOWN);
    let rest = diagnostics.len() - excerpts;
    assert!(
        rendered.contains(&format!("{rest} more problems, without excerpts:")),
        "{rendered}"
    );
    // The last key is on line 5 + 120, each line naming its place.
    assert!(
        rendered.contains("unknown key `bogus_119` in [stages.s.params] at "),
        "{rendered}"
    );
    assert!(rendered.contains(":125:1"), "{rendered}");
}

/// What the simulator cannot run is refused by `check` (and so by `--set`), not accepted and
/// then refused or stalled in the stage: a world under 16 cells, a cell side outside
/// 1 cm..1 m, a depth range past what `u16` millimetres hold, a field of view under 1°.
#[test]
fn sensor_values_the_simulator_cannot_run_are_refused() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../pipelines/default.toml");
    let text = std::fs::read_to_string(&file).unwrap();
    for (line, bad) in [
        ("world_width = 64", "world_width = 1"),
        ("resolution_m = 0.125", "resolution_m = 1e308"),
        ("resolution_m = 0.125", "resolution_m = 5e-324"),
        ("max_range_m = 6.0", "max_range_m = 1e308"),
        ("fov_deg = 70.0", "fov_deg = 5e-324"),
        // (the value map's: a basis of infinities that the policy drops as malformed, and the
        // lockstep episode stalls)
        ("sigma_min = 0.05", "sigma_min = 1e308"),
        ("r_min = 0.01", "r_min = 1e308"),
    ] {
        assert!(text.contains(line), "{line}");
        // (checked as if it were the file, so its relative paths resolve; nothing is written
        // beside the repository's pipelines, which another test reads)
        let edited = text.replacen(line, bad, 1);
        let problems = sarex_pipeline::parse(&edited, &file).expect_err(bad);
        let key = bad.split(' ').next().unwrap();
        assert!(
            problems
                .problems()
                .iter()
                .any(|p| p.kind() == ProblemKind::OutOfRange && p.message().contains(key)),
            "{bad}: {problems}"
        );
    }
}

/// A simulated lockstep sensor without its `action` input would stall at frame 0 with no
/// message: `check` refuses it, and accepts it on the realtime clock or as a replay.
#[test]
fn a_lockstep_sensor_without_its_action_input_is_refused() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../pipelines/default.toml");
    let text = std::fs::read_to_string(&file).unwrap();
    let without = text.replacen("[stages.sensor.inputs]\naction = \"policy.action\"\n", "", 1);
    assert_ne!(without, text);
    let problems = sarex_pipeline::parse(&without, &file).unwrap_err();
    let problem = problems
        .problems()
        .iter()
        .find(|p| p.kind() == ProblemKind::MissingInput)
        .unwrap_or_else(|| panic!("{problems}"));
    assert!(
        problem
            .message()
            .contains("lockstep sensor `sensor` needs its `action` input"),
        "{problem}"
    );
    assert!(
        problem.hint().is_some_and(|h| h.contains("policy.action")),
        "{problem}"
    );
    let realtime = without.replacen("clock = \"lockstep\"", "clock = \"realtime\"", 1);
    assert!(sarex_pipeline::parse(&realtime, &file).is_ok());
}

//! Bad input gets an error that names the file and the line, and no partial output.

use crate::common::{Scratch, p, sarex_err};

#[test]
fn a_malformed_scene_line_is_located_and_nothing_is_written() {
    let dir = Scratch::new();
    let scenes = dir.write(
        "scenes.jsonl",
        "{\"objects\":[{\"class\":\"plate\",\"position\":[0,0,0]}],\"concepts\":[\"eating\"]}\n\n{\"objects\":[{\"class\":\"plate\",\"position\":[0,0]}],\"concepts\":[]}\n",
    );
    let out = dir.path("model.json");
    let err = sarex_err(["learn", "semantics", "--scenes", p(&scenes), "--out", p(&out)]);
    assert!(err.contains("scenes.jsonl:3:"), "{err}");
    assert!(
        err.contains("expected an array of length 3") || err.contains("length 3"),
        "{err}"
    );
    assert!(!out.exists());
}

#[test]
fn a_class_outside_the_given_vocabulary_names_its_line() {
    let dir = Scratch::new();
    let scenes = dir.write(
        "scenes.jsonl",
        "{\"objects\":[{\"class\":\"plate\",\"position\":[0,0,0]}],\"concepts\":[\"eating\"]}\n{\"objects\":[{\"class\":\"spork\",\"position\":[0,0,0]}],\"concepts\":[\"eating\"]}\n",
    );
    let out = dir.path("model.json");
    let err = sarex_err([
        "learn",
        "semantics",
        "--scenes",
        p(&scenes),
        "--out",
        p(&out),
        "--objects",
        "plate",
        "--concepts",
        "eating",
    ]);
    assert!(err.contains("scenes.jsonl:2:") && err.contains("spork"), "{err}");
    assert!(!out.exists());
}

const MODEL: &str = r#"{"objects":["plate","fork"],"concepts":["eating"],"affordance":[[0.5,0.5]],
"spatial":{"3d":{"mean":[[null,1.0],[1.0,null]],"std":[[null,0.1],[0.1,null]],"count":[[0,4],[4,0]]},
"planar":{"mean":[[null,1.0],[1.0,null]],"std":[[null,0.1],[0.1,null]],"count":[[0,4],[4,0]]}}}"#;

#[test]
fn an_unknown_detected_class_names_the_detection_line() {
    let dir = Scratch::new();
    let model = dir.write("model.json", MODEL);
    let det = dir.write(
        "det.json",
        "{\"detections\":[\n {\"class\":\"plate\",\"position\":[0,0,0],\"confidence\":0.9},\n {\"class\":\"spork\",\"position\":[0,0,0],\"confidence\":0.9}\n]}",
    );
    let err = sarex_err(["query", "--model", p(&model), "--detections", p(&det)]);
    assert!(err.contains("det.json:3:") && err.contains("spork"), "{err}");
}

#[test]
fn a_model_with_a_wrong_shape_names_the_key() {
    let dir = Scratch::new();
    let model = dir.write("model.json", &MODEL.replace("[[0.5,0.5]]", "[[0.5]]"));
    let det = dir.write("det.json", "{\"detections\":[]}");
    let err = sarex_err(["query", "--model", p(&model), "--detections", p(&det)]);
    assert!(
        err.contains("model.json:1:") && err.contains("affordance"),
        "{err}"
    );
    let model = dir.write(
        "model2.json",
        &MODEL.replace("\"count\":[[0,4],[4,0]]}}}", "\"count\":[[0,4],[0,0]]}}}"),
    );
    let err = sarex_err(["query", "--model", p(&model), "--detections", p(&det)]);
    assert!(
        err.contains("model2.json:") && err.contains("spatial.planar"),
        "{err}"
    );
}

#[test]
fn an_mdp_with_a_short_reward_is_located_and_nothing_is_written() {
    let dir = Scratch::new();
    let mdp = dir.write(
        "mdp.json",
        "{\n  \"width\": 3,\n  \"height\": 2,\n  \"reward\": [0, 0, 1],\n  \"gamma\": 0.9,\n  \"slip\": 0,\n  \"epsilon\": 0.01\n}\n",
    );
    let out = dir.path("solution.json");
    let err = sarex_err(["solve", "--mdp", p(&mdp), "--out", p(&out)]);
    assert!(
        err.contains("mdp.json:4:3:")
            && err.contains("reward")
            && err.contains("expected width * height = 6"),
        "{err}"
    );
    assert!(!out.exists());
    let mdp = dir.write(
        "bad-gamma.json",
        "{\"width\":1,\"height\":1,\"reward\":[0],\"gamma\":1.5,\"slip\":0,\"epsilon\":0.01}",
    );
    let err = sarex_err(["solve", "--mdp", p(&mdp), "--out", p(&out)]);
    assert!(
        err.contains("bad-gamma.json:1:") && err.contains("gamma"),
        "{err}"
    );
    let mdp = dir.write(
        "typo.json",
        "{\"width\":1,\"height\":1,\"reward\":[0],\"gama\":0.9,\"slip\":0,\"epsilon\":0.01}",
    );
    let err = sarex_err(["solve", "--mdp", p(&mdp), "--out", p(&out)]);
    assert!(err.contains("typo.json:1:") && err.contains("gama"), "{err}");
}

/// Sizes and thread counts have stated limits, refused before anything is started or
/// allocated: `--threads 5000` hung once thread creation failed, and a 100000-cell side
/// aborted allocating 80 GB.
#[test]
fn thread_counts_and_grid_sides_beyond_their_limits_are_refused_up_front() {
    let err = sarex_err(["solve", "--mdp", "x.json", "--out", "y.json", "--threads", "5000"]);
    assert!(
        err.contains("the thread count must be 1 to 256, got 5000"),
        "{err}"
    );
    let err = sarex_err(["solve", "--mdp", "x.json", "--out", "y.json", "--threads", "0"]);
    assert!(err.contains("must be 1 to 256, got 0"), "{err}");
    let err = sarex_err([
        "valuemap",
        "--model",
        "m.json",
        "--detections",
        "d.json",
        "--target",
        "cup",
        "--width",
        "100000",
        "--height",
        "100000",
        "--resolution",
        "0.1",
        "--origin",
        "0,0",
        "--out",
        "v.json",
    ]);
    assert!(err.contains("a grid side must be 1 to 4096, got 100000"), "{err}");
}

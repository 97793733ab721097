//! `sarex gen scenes`, `learn semantics`, `query` and `valuemap`, checked against
//! computations done independently in the test.

use crate::common::{Scratch, p, read_json, sarex_err, sarex_ok};

#[test]
fn gen_scenes_is_deterministic_and_in_the_documented_format() {
    let dir = Scratch::new();
    let (a, b, c) = (dir.path("a.jsonl"), dir.path("b.jsonl"), dir.path("c.jsonl"));
    sarex_ok(["gen", "scenes", "--count", "50", "--seed", "3", "--out", p(&a)]);
    sarex_ok(["gen", "scenes", "--count", "50", "--seed", "3", "--out", p(&b)]);
    sarex_ok(["gen", "scenes", "--count", "50", "--seed", "4", "--out", p(&c)]);
    let text = std::fs::read_to_string(&a).unwrap();
    assert_eq!(text, std::fs::read_to_string(&b).unwrap());
    assert_ne!(text, std::fs::read_to_string(&c).unwrap());
    assert_eq!(text.lines().count(), 50);
    for line in text.lines() {
        let scene: serde_json::Value = serde_json::from_str(line).unwrap();
        let objects = scene["objects"].as_array().unwrap();
        assert!(!objects.is_empty());
        for o in objects {
            assert!(o["class"].is_string());
            assert_eq!(o["position"].as_array().unwrap().len(), 3);
        }
        assert!(!scene["concepts"].as_array().unwrap().is_empty());
    }
}

/// Three scenes small enough to work out by hand (see the assertions).
const HAND_SCENES: &str = r#"{"objects":[{"class":"plate","position":[0,0,0]},{"class":"fork","position":[0.1,0,0]},{"class":"fork","position":[0.3,0,0]}],"concepts":["eating"]}
{"objects":[{"class":"cup","position":[2,2,1]}],"concepts":["drinking"]}

{"objects":[{"class":"plate","position":[1,1,0]},{"class":"fork","position":[1,1.2,0.15]},{"class":"cup","position":[5,5,5]}],"concepts":["eating","drinking"]}
{"objects":[{"class":"plate","position":[9,9,0]}],"concepts":[]}
"#;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * (1.0 + b.abs())
}

#[test]
fn learn_semantics_matches_hand_computed_statistics_and_least_squares() {
    let dir = Scratch::new();
    let scenes = dir.write("scenes.jsonl", HAND_SCENES);
    let model = dir.path("model.json");
    sarex_ok(["learn", "semantics", "--scenes", p(&scenes), "--out", p(&model)]);
    let m = read_json(&model);
    // Order of first appearance.
    assert_eq!(m["objects"], serde_json::json!(["plate", "fork", "cup"]));
    assert_eq!(m["concepts"], serde_json::json!(["eating", "drinking"]));
    let (plate, fork, cup) = (0, 1, 2);
    let stat = |metric: &str, what: &str, i: usize, j: usize| m["spatial"][metric][what][i][j].clone();
    // plate -> nearest fork, planar: 0.1 (scene 1) and 0.2 (scene 3).
    assert_eq!(stat("planar", "count", plate, fork), 2);
    assert!(close(stat("planar", "mean", plate, fork).as_f64().unwrap(), 0.15));
    assert!(close(stat("planar", "std", plate, fork).as_f64().unwrap(), 0.05));
    // fork -> nearest plate: 0.1, 0.3 and 0.2; population std sqrt(0.02 / 3).
    assert_eq!(stat("planar", "count", fork, plate), 3);
    assert!(close(stat("planar", "mean", fork, plate).as_f64().unwrap(), 0.2));
    assert!(close(
        stat("planar", "std", fork, plate).as_f64().unwrap(),
        (0.02f64 / 3.0).sqrt()
    ));
    // 3d differs only in scene 3, where the fork is 0.15 m higher: 0.25 instead of 0.2.
    assert!(close(
        stat("3d", "mean", plate, fork).as_f64().unwrap(),
        (0.1 + 0.25) / 2.0
    ));
    // plate and cup meet once; fork->cup distance sqrt(4^2 + 3.8^2 + 4.85^2) in 3d.
    assert_eq!(stat("3d", "count", plate, cup), 1);
    let d: f64 = (16.0f64 + 3.8 * 3.8 + 4.85 * 4.85).sqrt();
    assert!(close(stat("3d", "mean", fork, cup).as_f64().unwrap(), d));
    assert!(close(stat("3d", "std", fork, cup).as_f64().unwrap(), 0.0));
    // Count 0 gives null mean and std.
    assert_eq!(stat("planar", "count", cup, cup), 0);
    assert!(stat("planar", "mean", cup, cup).is_null());
    assert!(stat("planar", "std", cup, cup).is_null());

    // Affordance: the unlabelled scene is skipped. X (presence) and Y (normalised labels):
    // X = [[1,1,0],[0,0,1],[1,1,1]], Y = [[1,0],[0,1],[.5,.5]]. plate and fork always appear
    // together, so X is rank 2 and the minimum-norm solution splits their weight equally:
    // with u = plate+fork (a single column [1,0,1] of weight 2 per unit), solving
    // [[1,0],[0,1],[1,1]] w' = Y gives w' = [[5/6,-1/6],[-1/6,5/6]], and W rows for plate
    // and fork are each half of w'[0].
    let a = &m["affordance"];
    let expect = [
        [5.0 / 12.0, 5.0 / 12.0, -1.0 / 6.0],
        [-1.0 / 12.0, -1.0 / 12.0, 5.0 / 6.0],
    ];
    for (j, row) in expect.iter().enumerate() {
        for (i, &value) in row.iter().enumerate() {
            let got = a[j][i].as_f64().unwrap();
            assert!(
                (got - value).abs() < 1e-12,
                "M[{j}][{i}] = {got}, expected {value}"
            );
        }
    }
}

#[test]
fn learn_semantics_fit_flag_selects_the_simplex_fit() {
    let dir = Scratch::new();
    let scenes = dir.write("scenes.jsonl", HAND_SCENES);
    let (ls, simplex) = (dir.path("ls.json"), dir.path("simplex.json"));
    sarex_ok(["learn", "semantics", "--scenes", p(&scenes), "--out", p(&ls)]);
    assert_eq!(read_json(&ls)["affordance_fit"], "least_squares");
    sarex_ok([
        "learn",
        "semantics",
        "--scenes",
        p(&scenes),
        "--out",
        p(&simplex),
        "--fit",
        "simplex",
    ]);
    let m = read_json(&simplex);
    assert_eq!(m["affordance_fit"], "simplex");
    // X = [[1,1,0],[0,0,1],[1,1,1]] (plate, fork, cup), Y = [[1,0],[0,1],[.5,.5]]. With
    // u = w_plate + w_fork and 1 − u = w_cup, X w = (u, 1 − u, 1) for every row on the
    // simplex. Eating: (u − 1)² + (1 − u)² + 1/4 is least at u = 1; drinking: u² + u² + 1/4
    // at u = 0. So M = [[u: 1, cup: 0], [u: 0, cup: 1]] (plate and fork share u: not unique).
    let row = |j: usize| -> Vec<f64> { (0..3).map(|i| m["affordance"][j][i].as_f64().unwrap()).collect() };
    let (eating, drinking) = (row(0), row(1));
    assert!(eating.iter().chain(&drinking).all(|&w| w >= 0.0));
    assert!(
        (eating[0] + eating[1] - 1.0).abs() < 1e-12 && eating[2].abs() < 1e-12,
        "{eating:?}"
    );
    assert!(
        (drinking[0] + drinking[1]).abs() < 1e-12 && (drinking[2] - 1.0).abs() < 1e-12,
        "{drinking:?}"
    );
    // The file loads back for a query.
    let det = dir.write(
        "det.json",
        r#"{"detections":[{"class":"cup","position":[0,0,0],"confidence":0.9}]}"#,
    );
    let answer: serde_json::Value = serde_json::from_str(&sarex_ok([
        "query",
        "--model",
        p(&simplex),
        "--detections",
        p(&det),
    ]))
    .unwrap();
    assert!(
        (answer["concepts"][1]["p"].as_f64().unwrap() - 0.9).abs() < 1e-12,
        "{answer}"
    );
    let err = sarex_err([
        "learn",
        "semantics",
        "--scenes",
        p(&scenes),
        "--out",
        p(&simplex),
        "--fit",
        "lasso",
    ]);
    assert!(err.contains("least-squares") && err.contains("simplex"), "{err}");
}

#[test]
fn learn_semantics_honours_a_given_vocabulary_order() {
    let dir = Scratch::new();
    let scenes = dir.write("scenes.jsonl", HAND_SCENES);
    let model = dir.path("model.json");
    sarex_ok([
        "learn",
        "semantics",
        "--scenes",
        p(&scenes),
        "--out",
        p(&model),
        "--objects",
        "cup,fork,plate,spoon",
        "--concepts",
        "drinking,eating",
    ]);
    let m = read_json(&model);
    assert_eq!(m["objects"], serde_json::json!(["cup", "fork", "plate", "spoon"]));
    assert_eq!(m["concepts"], serde_json::json!(["drinking", "eating"]));
    // spoon never appears: its column of M is zero (minimum norm) and its counts are 0.
    for j in 0..2 {
        assert_eq!(m["affordance"][j][3].as_f64().unwrap(), 0.0);
    }
    assert_eq!(m["spatial"]["3d"]["count"][3], serde_json::json!([0, 0, 0, 0]));
}

#[test]
fn query_matches_the_model_algebra() {
    let dir = Scratch::new();
    let scenes = dir.path("scenes.jsonl");
    let model_path = dir.path("model.json");
    sarex_ok([
        "gen",
        "scenes",
        "--count",
        "400",
        "--seed",
        "2",
        "--out",
        p(&scenes),
    ]);
    sarex_ok([
        "learn",
        "semantics",
        "--scenes",
        p(&scenes),
        "--out",
        p(&model_path),
    ]);
    let detections = dir.write(
        "det.json",
        r#"{"detections":[{"class":"plate","position":[1,1,0.76],"confidence":0.9},
            {"class":"plate","position":[3,1,0.76],"confidence":0.4},
            {"class":"fork","position":[1.1,1,0.76],"confidence":0.3}]}"#,
    );
    let out = sarex_ok([
        "query",
        "--model",
        p(&model_path),
        "--detections",
        p(&detections),
        "--tau",
        "0.5",
    ]);
    let answer: serde_json::Value = serde_json::from_str(&out).unwrap();
    let model = read_json(&model_path);
    let objects: Vec<String> = serde_json::from_value(model["objects"].clone()).unwrap();
    let concepts: Vec<String> = serde_json::from_value(model["concepts"].clone()).unwrap();
    let matrix: Vec<Vec<f64>> = serde_json::from_value(model["affordance"].clone()).unwrap();
    let mut x = vec![0.0; objects.len()];
    x[objects.iter().position(|o| o == "plate").unwrap()] = 0.9; // highest of 0.9 and 0.4
    x[objects.iter().position(|o| o == "fork").unwrap()] = 0.3;
    let y: Vec<f64> = matrix
        .iter()
        .map(|row| row.iter().zip(&x).map(|(m, x)| m * x).sum())
        .collect();
    let x_star: Vec<f64> = (0..objects.len())
        .map(|i| (0..concepts.len()).map(|j| matrix[j][i] * y[j]).sum())
        .collect();
    let z: Vec<f64> = x_star.iter().zip(&x).map(|(s, x)| s - x).collect();
    for (j, name) in concepts.iter().enumerate() {
        assert_eq!(answer["concepts"][j]["name"], name.as_str());
        assert!((answer["concepts"][j]["p"].as_f64().unwrap() - y[j]).abs() < 1e-12);
    }
    for (i, name) in objects.iter().enumerate() {
        assert_eq!(answer["correlated"][i]["name"], name.as_str());
        assert!((answer["correlated"][i]["x_star"].as_f64().unwrap() - x_star[i]).abs() < 1e-12);
        assert!((answer["neediness"][i]["z"].as_f64().unwrap() - z[i]).abs() < 1e-12);
    }
    let mut order: Vec<usize> = (0..objects.len()).filter(|&i| x[i] < 0.5).collect();
    order.sort_by(|&a, &b| z[b].total_cmp(&z[a]).then(a.cmp(&b)));
    let expected: Vec<&str> = order.iter().map(|&i| objects[i].as_str()).collect();
    let got: Vec<&str> = answer["search_order"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(got, expected);
    assert!(
        !got.contains(&"plate"),
        "plate was detected with confidence 0.9 >= tau"
    );
    assert!(got.contains(&"fork"), "fork at 0.3 < tau is still searched for");
}

/// A model written by hand: fork sits 1 m from a plate (sigma 0.1 m, so mu/sigma = 10 and the
/// truncation's denominator is 1 to double precision).
const HAND_MODEL: &str = r#"{"objects":["plate","fork"],"concepts":["eating"],"affordance":[[0.5,0.5]],
"spatial":{"3d":{"mean":[[null,1.0],[1.0,null]],"std":[[null,0.1],[0.1,null]],"count":[[0,4],[4,0]]},
"planar":{"mean":[[null,1.0],[1.0,null]],"std":[[null,0.01],[0.1,null]],"count":[[0,4],[4,0]]}}}"#;

fn gaussian(d: f64, mu: f64, sigma: f64) -> f64 {
    (-0.5 * ((d - mu) / sigma).powi(2)).exp() / (sigma * (2.0 * std::f64::consts::PI).sqrt())
}

#[test]
fn valuemap_follows_the_cell_centre_convention_and_eq_3_5() {
    let dir = Scratch::new();
    let model = dir.write("model.json", HAND_MODEL);
    let detections = dir.write(
        "det.json",
        r#"{"detections":[{"class":"plate","position":[0.2,0.3,0.8],"confidence":0.8},
            {"class":"fork","position":[5,5,5],"confidence":1.0}]}"#,
    );
    let run = |metric: &str, z: &str, name: &str| {
        let out = dir.path(name);
        sarex_ok([
            "valuemap",
            "--model",
            p(&model),
            "--detections",
            p(&detections),
            "--target",
            "fork",
            "--width",
            "4",
            "--height",
            "3",
            "--resolution",
            "0.5",
            "--origin",
            "-1,-0.5",
            "--metric",
            metric,
            "--z",
            z,
            "--out",
            p(&out),
        ]);
        read_json(&out)
    };
    let expected = |col: usize, row: usize, z: Option<f64>| {
        let (x, y) = (-1.0 + (col as f64 + 0.5) * 0.5, -0.5 + (row as f64 + 0.5) * 0.5);
        let planar = ((x - 0.2f64).powi(2) + (y - 0.3f64).powi(2)).sqrt();
        let d = z.map_or(planar, |z| (planar * planar + (z - 0.8f64).powi(2)).sqrt());
        // The fork detection is the target's own class and is ignored.
        gaussian(d, 1.0, 0.1) * 0.8
    };
    for (metric, z, zf) in [
        ("3d", "0.8", Some(0.8)),
        ("3d", "0", Some(0.0)),
        ("planar", "0", None),
    ] {
        let map = run(metric, z, &format!("{metric}-{z}.json"));
        assert_eq!(map["width"], 4);
        assert_eq!(map["height"], 3);
        let values = map["values"].as_array().unwrap();
        assert_eq!(values.len(), 12);
        for row in 0..3 {
            for col in 0..4 {
                let got = values[row * 4 + col].as_f64().unwrap();
                let want = expected(col, row, zf);
                assert!(
                    (got - want).abs() <= 1e-12 * want.max(1e-300),
                    "{metric} z={z} ({col},{row}): {got} vs {want}"
                );
            }
        }
    }
    // The planar fork->plate std (0.1) is used, not plate->fork's 0.01; and a higher floor
    // replaces it.
    let out = dir.path("floored.json");
    sarex_ok([
        "valuemap",
        "--model",
        p(&model),
        "--detections",
        p(&detections),
        "--target",
        "fork",
        "--width",
        "1",
        "--height",
        "1",
        "--resolution",
        "1",
        "--origin",
        "0,0",
        "--sigma-min",
        "0.5",
        "--out",
        p(&out),
    ]);
    let d = ((0.5f64 - 0.2).powi(2) + (0.5f64 - 0.3).powi(2)).sqrt();
    let got = read_json(&out)["values"][0].as_f64().unwrap();
    let want = gaussian(d, 1.0, 0.5) * 0.8 / 0.977_249_868_051_820_8; // 1 - Phi(-2)
    assert!((got - want).abs() < 1e-12, "{got} vs {want}");
}

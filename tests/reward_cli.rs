//! `sarex gen demos`, `learn reward` and `eval irl`.

use crate::common::{Scratch, p, read_json, sarex_err, sarex_ok};

#[test]
fn demos_learn_with_each_method_and_lfd_stays_on_the_simplex() {
    let dir = Scratch::new();
    let (demos, basis, truth) = (
        dir.path("demos.jsonl"),
        dir.path("basis.json"),
        dir.path("truth.json"),
    );
    sarex_ok([
        "gen",
        "demos",
        "--seed",
        "3",
        "--count",
        "6",
        "--length",
        "15",
        "--out",
        p(&demos),
        "--basis-out",
        p(&basis),
        "--truth-out",
        p(&truth),
    ]);
    let b = read_json(&basis);
    let n_b = b["features"].as_array().unwrap().len();
    assert_eq!(n_b, 3 + 3, "three value maps and three clearances");
    let t = read_json(&truth);
    let true_sum: f64 = t["weights"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w.as_f64().unwrap())
        .sum();
    assert!((true_sum - 1.0).abs() < 1e-12);
    let lines = std::fs::read_to_string(&demos).unwrap();
    assert_eq!(lines.lines().count(), 6);
    for line in lines.lines() {
        let d: serde_json::Value = serde_json::from_str(line).unwrap();
        assert_eq!(d["states"].as_array().unwrap().len(), 16);
        assert_eq!(d["actions"].as_array().unwrap().len(), 15);
    }
    for method in ["lfd", "projection", "maxent"] {
        let out = dir.path(&format!("{method}.json"));
        sarex_ok([
            "learn",
            "reward",
            "--method",
            method,
            "--demos",
            p(&demos),
            "--basis",
            p(&basis),
            "--out",
            p(&out),
        ]);
        let w = read_json(&out);
        assert_eq!(w["method"], method);
        let weights: Vec<f64> = serde_json::from_value(w["weights"].clone()).unwrap();
        assert_eq!(weights.len(), n_b);
        assert!(weights.iter().all(|x| x.is_finite()));
        let solves = w["mdp_solves"].as_u64().unwrap();
        if method == "lfd" {
            assert_eq!(solves, 0, "LfD-IRL solves no MDP");
            assert!(weights.iter().all(|&x| (0.0..=1.0).contains(&x)));
            assert!((weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        } else {
            assert!(solves >= 1);
        }
    }
}

#[test]
fn a_demonstration_that_teleports_is_rejected_with_its_line() {
    let dir = Scratch::new();
    let (demos, basis) = (dir.path("demos.jsonl"), dir.path("basis.json"));
    sarex_ok([
        "gen",
        "demos",
        "--count",
        "2",
        "--length",
        "5",
        "--width",
        "16",
        "--height",
        "16",
        "--out",
        p(&demos),
        "--basis-out",
        p(&basis),
    ]);
    let text = std::fs::read_to_string(&demos).unwrap();
    let mut second: serde_json::Value = serde_json::from_str(text.lines().nth(1).unwrap()).unwrap();
    let start = second["states"][0].as_u64().unwrap();
    second["states"][1] = serde_json::json!(start + 32); // two rows away in one step
    let bad = dir.write(
        "bad.jsonl",
        &format!("{}\n{}\n", text.lines().next().unwrap(), second),
    );
    let out = dir.path("w.json");
    let err = sarex_err([
        "learn",
        "reward",
        "--method",
        "lfd",
        "--demos",
        p(&bad),
        "--basis",
        p(&basis),
        "--out",
        p(&out),
    ]);
    assert!(err.contains("bad.jsonl:2:"), "{err}");
    assert!(!out.exists());
}

#[test]
fn eval_irl_writes_one_row_per_method_and_count() {
    let dir = Scratch::new();
    let csv = dir.path("eval.csv");
    let table = sarex_ok([
        "eval",
        "irl",
        "--problems",
        "1",
        "--demos",
        "1,2",
        "--size",
        "16",
        "--length",
        "10",
        "--csv",
        p(&csv),
    ]);
    assert!(table.contains("EVD") && table.contains("projection"), "{table}");
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "method,demos,problems,evd,agreement,cosine,learn_seconds,mdp_solves"
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 6);
    for row in &rows {
        let evd: f64 = row[3].parse().unwrap();
        let agreement: f64 = row[4].parse().unwrap();
        assert!(evd >= -1e-6, "EVD is never (meaningfully) negative: {row:?}");
        assert!((0.0..=1.0).contains(&agreement));
    }
}

/// Sizes past their stated limits are refused before anything is built (a 100,000-cell side
/// would allocate gigabytes).
#[test]
fn gen_demos_refuses_sizes_past_their_limits() {
    let dir = Scratch::new();
    let (demos, basis) = (dir.path("demos.jsonl"), dir.path("basis.json"));
    for (flags, says) in [
        (
            &["--width", "100000"][..],
            "--width 100000: a world side is 16 to 4096 cells",
        ),
        (&["--height", "8"], "--height 8"),
        (
            &["--count", "1000000", "--length", "1000000"],
            "at most 10000000 states",
        ),
        (&["--resolution", "0"], "--resolution 0"),
        (&["--targets", "0"], "--targets 0"),
        (&["--gamma", "1"], "--gamma"),
    ] {
        let mut args = vec!["gen", "demos", "--out", p(&demos), "--basis-out", p(&basis)];
        args.extend_from_slice(flags);
        let err = sarex_err(args);
        assert!(err.contains(says), "{flags:?}: {err}");
        assert!(!basis.exists(), "{flags:?}: nothing is written");
    }
}

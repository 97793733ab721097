//! `sarex solve` against closed forms.

use crate::common::{Scratch, p, read_json, sarex_ok};

#[test]
fn corridor_values_are_discounted_geometric_and_ties_go_to_the_lowest_action() {
    // 1 x 6 corridor, reward 1 in the rightmost cell, no slip. The robot keeps bumping into
    // the east wall there (R received where the action is taken): V(goal) = 1 / (1 - gamma),
    // and k cells away V = gamma^k / (1 - gamma). A second, fully blocked row checks that
    // blocked cells get value 0 and policy -1 and act as walls.
    let dir = Scratch::new();
    let (gamma, epsilon) = (0.9f64, 1e-6);
    let mdp = dir.write(
        "mdp.json",
        &serde_json::json!({
            "width": 6, "height": 2,
            "blocked": [0,0,0,0,0,0, 1,1,1,1,1,1],
            "reward": [0,0,0,0,0,1, 0,0,0,0,0,0],
            "gamma": gamma, "slip": 0.0, "epsilon": epsilon
        })
        .to_string(),
    );
    let out = dir.path("solution.json");
    sarex_ok(["solve", "--mdp", p(&mdp), "--out", p(&out)]);
    let s = read_json(&out);
    let values = s["values"].as_array().unwrap();
    let policy = s["policy"].as_array().unwrap();
    for (col, value) in values.iter().enumerate().take(6) {
        let k = (5 - col) as i32;
        let exact = gamma.powi(k) / (1.0 - gamma);
        let got = value.as_f64().unwrap();
        assert!((got - exact).abs() < epsilon, "col {col}: {got} vs {exact}");
    }
    for (col, action) in policy.iter().enumerate().take(5) {
        assert_eq!(action, 3, "col {col} heads right");
    }
    // At the goal forward, backward and right all stay put: a three-way tie, lowest index.
    assert_eq!(policy[5], 0);
    for col in 6..12 {
        assert_eq!(policy[col], -1);
        assert_eq!(values[col].as_f64().unwrap(), 0.0);
    }
    assert!(s["iterations"].as_u64().unwrap() > 0);
    assert!(s["solve_seconds"].as_f64().unwrap() >= 0.0);
}

#[test]
fn blocked_is_optional_and_threads_do_not_change_the_answer() {
    let dir = Scratch::new();
    let n = 40 * 30;
    let reward: Vec<f64> = (0..n).map(|i| ((i * 7919) % 101) as f64 / 100.0).collect();
    let mdp = dir.write(
        "mdp.json",
        &serde_json::json!({"width": 40, "height": 30, "reward": reward, "gamma": 0.95, "slip": 0.2, "epsilon": 1e-4})
            .to_string(),
    );
    let (one, two) = (dir.path("one.json"), dir.path("two.json"));
    sarex_ok(["solve", "--mdp", p(&mdp), "--out", p(&one), "--threads", "1"]);
    sarex_ok(["solve", "--mdp", p(&mdp), "--out", p(&two), "--threads", "2"]);
    let (a, b) = (read_json(&one), read_json(&two));
    assert_eq!(a["values"], b["values"]);
    assert_eq!(a["policy"], b["policy"]);
    assert!(
        a["policy"]
            .as_array()
            .unwrap()
            .iter()
            .all(|v| (0..4).contains(&v.as_i64().unwrap()))
    );
}

//! `sarex bench pipeline --quick`: the 30 Hz run and the rate search's machinery, on tiny runs.

use crate::common::sarex_ok;

/// Every section and row of the benchmark is printed (the 30 Hz run's stage table and
/// profile, the search's trials, the verdict lines), its JSON line describes the trials, and
/// no run leaves anything in shared memory.
#[test]
fn bench_pipeline_quick_prints_every_row_and_leaves_no_shared_memory() {
    let out = sarex_ok(["bench", "pipeline", "--quick", "--json"]);
    for stage in ["sensor", "adapter", "semantic", "valuemap", "policy"] {
        assert!(
            out.contains(&format!("| {stage} | ")),
            "no `{stage}` row in:\n{out}"
        );
    }
    for text in [
        "policy.action        end to end",
        "| the file as is | 30 | ",
        // (which rates the search tries depends on how the machine keeps up: any trial row)
        "| trial | ",
        "max sustained",
        "first failing rate",
    ] {
        assert!(out.contains(text), "no `{text}` in:\n{out}");
    }
    let json: serde_json::Value =
        serde_json::from_str(out.lines().last().expect("a JSON line")).expect("the last line is JSON");
    let doc = &json["pipeline"];
    assert_eq!(doc["file_rate_hz"], 30.0);
    let trials = doc["trials"].as_array().expect("trials");
    assert!((1..=3).contains(&trials.len()), "{doc}");
    for trial in trials {
        assert!(trial["frames"].as_u64().is_some_and(|n| n > 0), "{trial}");
        assert!(
            trial["end_to_end"]["count"].as_u64().is_some_and(|n| n > 0),
            "{trial}"
        );
        assert!(trial["sustained"].is_boolean(), "{trial}");
    }
    for prefix in doc["prefixes"].as_array().expect("prefixes") {
        let prefix = prefix.as_str().expect("a prefix");
        let left = sarex_stage_runtime::prefixed_entries(prefix);
        assert!(left.is_empty(), "left behind under {prefix}: {left:?}");
    }
}

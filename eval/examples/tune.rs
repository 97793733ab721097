//! Tuning aid: the LfD policy with a given weights file and parameter overrides, on seeds you
//! name (keep them apart from the seeds you report on; the defaults were chosen on 2000-2199).
//!
//!     cargo run --release -p sarex-eval --example tune -- EPISODES FIRST_SEED WEIGHTS.json [stage.key=VALUE ...]
//!
//! With `SHOW=1` it prints every episode's targets and outcomes.
use rayon::prelude::*;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: u64 = args[1].parse().unwrap();
    let first: u64 = args[2].parse().unwrap();
    let weights = &args[3];
    let mut over: Vec<(&str, &str, toml::Value)> = vec![
        ("policy", "method", toml::Value::String("lfd".into())),
        ("policy", "weights", toml::Value::String(weights.clone())),
    ];
    for kv in &args[4..] {
        let (k, v) = kv.split_once('=').unwrap();
        let (stage, key) = k.split_once('.').unwrap();
        let stage: &'static str = Box::leak(stage.to_string().into_boxed_str());
        let key: &'static str = Box::leak(key.to_string().into_boxed_str());
        over.push((stage, key, sarex_pipeline::parse_toml_value(v)));
    }
    let setup =
        sarex_eval::episode::Setup::from_pipeline(std::path::Path::new("pipelines/default.toml"), &over)
            .unwrap();
    let eps: Vec<_> = (first..first + n)
        .into_par_iter()
        .map(|s| sarex_eval::episode::run(&setup, s, 300, false).unwrap().0)
        .collect();
    print!(
        "{}",
        sarex_eval::explore::table(&[sarex_eval::explore::row("try", &eps)])
    );
    if std::env::var("SHOW").is_ok() {
        for e in &eps {
            let mut d = e.path.clone();
            d.sort_unstable();
            d.dedup();
            println!(
                "seed {} steps {} {} ok={} distinct {} last {:?} targets {:?}",
                e.seed,
                e.steps,
                e.ended,
                e.success,
                d.len(),
                &e.path[e.path.len().saturating_sub(6)..],
                e.targets
                    .iter()
                    .map(|t| format!(
                        "{}:{:?}@{:?}{}",
                        t.class,
                        t.outcome,
                        t.frame,
                        if t.in_world { "" } else { "(absent)" }
                    ))
                    .collect::<Vec<_>>()
            );
        }
    }
}

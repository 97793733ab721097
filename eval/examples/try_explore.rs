//! Runs a few explore episodes and prints the table (development aid).
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(10);
    let first: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1000);
    let policies: Vec<String> = args
        .get(3)
        .map(|s| s.split(',').map(String::from).collect())
        .unwrap_or_else(|| vec!["lfd".into(), "frontier".into(), "oracle".into()]);
    let opts = sarex_eval::explore::Options {
        pipeline: std::path::Path::new("pipelines/default.toml"),
        policies,
        episodes: n,
        first_seed: first,
        max_steps: 300,
    };
    let t = std::time::Instant::now();
    let r = sarex_eval::explore::run(&opts, &|| {}).unwrap();
    print!("{}", sarex_eval::explore::table(&r.rows));
    eprintln!("{:.1}s", t.elapsed().as_secs_f64());
    if std::env::var("SHOW").is_ok() {
        for (p, eps) in &r.episodes {
            for e in eps {
                println!(
                    "{p} seed {} steps {} {} ok={} targets {:?} concepts {:?}",
                    e.seed,
                    e.steps,
                    e.ended,
                    e.success,
                    e.targets
                        .iter()
                        .map(|t| format!(
                            "{}:{:?}@{:?}{}",
                            t.class,
                            t.outcome,
                            t.frame,
                            if t.in_world { "" } else { "(absent)" }
                        ))
                        .collect::<Vec<_>>(),
                    e.concepts
                        .iter()
                        .map(|c| format!("{} {:.2}", c.0, c.1))
                        .collect::<Vec<_>>()
                );
            }
        }
    }
}

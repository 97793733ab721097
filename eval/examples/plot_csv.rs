//! Redraws the success/SPL plot of a table written by `sarex eval explore --csv`.
//!
//!     cargo run --release -p sarex-eval --example plot_csv -- explore.csv explore.png

use sarex_eval::explore::Row;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (Some(csv), Some(out)) = (args.get(1), args.get(2)) else {
        eprintln!("usage: plot_csv TABLE.csv OUT.png|svg");
        std::process::exit(2);
    };
    let text = std::fs::read_to_string(csv).unwrap_or_else(|e| panic!("{csv}: {e}"));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let rows: Vec<Row> = lines
        .map(|line| {
            let cells: Vec<&str> = line.split(',').collect();
            let get = |name: &str| cells[header.iter().position(|h| *h == name).expect(name)];
            let f = |name: &str| get(name).parse::<f64>().expect(name);
            let n = |name: &str| get(name).parse::<usize>().expect(name);
            Row {
                policy: get("policy").to_owned(),
                episodes: n("episodes"),
                success_rate: f("success_rate"),
                success_interval: (f("success_lo"), f("success_hi")),
                spl: f("spl"),
                spl_interval: (f("spl_lo"), f("spl_hi")),
                mean_steps: f("mean_steps"),
                targets_found: n("targets_found"),
                targets_present: n("targets_present"),
                targets_absent: n("targets_absent"),
                absent_declared: n("absent_declared"),
                false_absent: n("false_absent"),
                no_targets: n("no_targets"),
            }
        })
        .collect();
    sarex_eval::plot::results(&rows, std::path::Path::new(out)).unwrap_or_else(|e| panic!("{e}"));
}

//! `sarex export`: a recording viewable in Foxglove, or as JSON lines.

use std::io::BufWriter;

use anyhow::{Context, bail};
use sarex_record::export::{self, ExportOptions, ExportReport};
use sarex_record::read::DamageKind;

use crate::cli::ExportArgs;

/// Reads `args.file`, writes `args.output` (through a temporary file) and the episode plot
/// (`--plot`), prints what was exported. A damaged input still gives an output with
/// everything readable, and then fails naming the byte offset of the damage (with
/// `--keep-going`, says so as a warning and succeeds).
pub fn export(args: &ExportArgs) -> anyhow::Result<()> {
    if let Some(plot) = &args.plot {
        crate::commands::profile::check_plot_path(plot)?;
    }
    let path = &args.file;
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    if let Some(plot) = &args.plot {
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
        crate::commands::plot::draw_recording(&bytes, name.as_deref(), plot)
            .with_context(|| format!("drawing the episode of {}", path.display()))?;
        println!("episode plot: {}", plot.display());
    }
    let Some(output) = &args.output else {
        return Ok(());
    };
    export_to(args, &bytes, output)
}

/// The export proper, of the recording `bytes` into `output`.
fn export_to(args: &ExportArgs, bytes: &[u8], output: &std::path::Path) -> anyhow::Result<()> {
    let path = &args.file;
    let options = ExportOptions {
        topics: args
            .topics
            .iter()
            .map(|t| t.trim().to_owned())
            .filter(|t| !t.is_empty())
            .collect(),
        compression: Some(crate::cli::chosen(args.compression, args.no_compression)),
        times: args.times,
    };
    let tmp = crate::files::temporary_path(output);
    let result = (|| -> anyhow::Result<ExportReport> {
        if args.ros2 {
            let compression = options.compression.unwrap_or_default();
            Ok(sarex_record::export_ros2::export_ros2(bytes, &tmp, compression)?)
        } else if args.jsonl {
            let file =
                std::fs::File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
            let mut out = BufWriter::new(file);
            Ok(export::export_jsonl(bytes, &mut out, &options)?)
        } else {
            Ok(export::export_mcap(bytes, &tmp, &options)?)
        }
    })();
    let report = match result {
        Ok(report)
            if report
                .outcome
                .damage
                .as_ref()
                .is_some_and(|d| d.kind == DamageKind::NotMcap) =>
        {
            let _ = std::fs::remove_file(&tmp);
            bail!(
                "{}: {}",
                path.display(),
                report.outcome.damage.as_ref().map_or("", |d| &d.message)
            );
        }
        Ok(report) if !report.unmatched.is_empty() => {
            let _ = std::fs::remove_file(&tmp);
            bail!(
                "--topics: {} matched no channel of {}",
                report.unmatched.join(", "),
                path.display()
            );
        }
        Ok(report) => report,
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            return Err(e.context(format!("exporting {}", path.display())));
        }
    };
    std::fs::rename(&tmp, output)
        .with_context(|| format!("cannot move the export into place at {}", output.display()))?;
    if args.jsonl {
        println!("exported {} messages to {}", report.messages, output.display());
    } else if args.ros2 {
        println!(
            "exported {} recorded messages as {} ROS 2 messages to {} (rosbag2 MCAP)",
            report.messages,
            report.messages + report.derived,
            output.display()
        );
    } else {
        println!(
            "exported {} messages and {} derived Foxglove messages to {}",
            report.messages,
            report.derived,
            output.display()
        );
    }
    if report.undecoded > 0 {
        eprintln!(
            "warning: {} messages could not be decoded by sarex ({})",
            report.undecoded,
            if args.jsonl {
                "left out of the JSON lines"
            } else if args.ros2 {
                "no ROS 2 type: left out of the bag"
            } else {
                "copied, without Foxglove messages"
            }
        );
    }
    for skipped in &report.outcome.skipped {
        eprintln!("note: {skipped}");
    }
    let lost = if let Some(damage) = &report.outcome.damage {
        Some(format!(
            "{}: damaged at byte {}: {}; {} holds what was readable before it",
            path.display(),
            damage.offset,
            damage.message,
            output.display()
        ))
    } else {
        report.outcome.bad_records.first().map(|first| {
            let n = report.outcome.bad_records.len();
            format!(
                "{}: {n} unreadable record{} (the rest was exported), the first at byte {}: {}",
                path.display(),
                if n == 1 { "" } else { "s" },
                first.offset,
                first.message
            )
        })
    };
    match lost {
        Some(lost) if args.keep_going => eprintln!("warning: {lost} (accepted: --keep-going)"),
        Some(lost) => bail!("{lost}; --keep-going accepts the partial export"),
        None => {}
    }
    Ok(())
}

//! `sarex info`: describe an MCAP recording.

use anyhow::{Context, bail};
use sarex_record::inspect;
use sarex_record::read::DamageKind;

use crate::cli::InfoArgs;

/// Prints the report on `args.file` (text, or JSON with `--json`). A file that is not MCAP is
/// an error without a report; a damaged file prints what was readable and then fails, naming
/// the byte offset of the damage.
pub fn info(args: &InfoArgs) -> anyhow::Result<()> {
    let path = &args.file;
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let info = inspect::inspect(path, &bytes);
    if let Some(damage) = &info.damage
        && damage.kind == DamageKind::NotMcap
    {
        bail!("{}: {}", path.display(), damage.message);
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&info)?);
    } else {
        print!("{info}");
    }
    if let Some(damage) = &info.damage {
        bail!(
            "{}: damaged at byte {}: {}; the report shows what was readable before it",
            path.display(),
            damage.offset,
            damage.message
        );
    }
    if let Some(first) = info.bad_records.first() {
        let n = info.bad_records.len();
        bail!(
            "{}: {n} unreadable record{} (the rest was read), the first at byte {}: {}",
            path.display(),
            if n == 1 { "" } else { "s" },
            first.offset,
            first.message
        );
    }
    Ok(())
}

//! A pipeline file's stages as written, without validating the file: what a tool reading a
//! recording needs (stage names by index, a stage's kind and params) when the file's model
//! files or binaries are no longer where they were.

use toml::de::{DeTable, DeValue};

/// One `[stages.NAME]` table as written.
#[derive(Debug, Clone, PartialEq)]
pub struct StageOutline {
    /// The stage name; its position in the returned list is its index (the `stage` of trace
    /// hops).
    pub name: String,
    /// `kind`, if it is a string.
    pub kind: Option<String>,
    /// `[stages.NAME.params]` (empty if absent or not a table).
    pub params: toml::Table,
}

/// The stages of pipeline-file text in file order, or the TOML parser's message when `text`
/// is not TOML. Nothing else is checked; an entry of `[stages]` that is not a table is
/// skipped.
pub fn outline(text: &str) -> Result<Vec<StageOutline>, String> {
    let values: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| e.message().trim().to_owned())?;
    // (toml::Table is sorted by key; the spanned parse gives the file order)
    let spanned = DeTable::parse(text).map_err(|e| e.message().trim().to_owned())?;
    let mut names: Vec<(usize, String)> = match spanned.get_ref().get("stages").map(|v| v.get_ref()) {
        Some(DeValue::Table(stages)) => stages
            .iter()
            .map(|(name, _)| (name.span().start, name.get_ref().to_string()))
            .collect(),
        _ => Vec::new(),
    };
    names.sort_unstable();
    let stages = values.get("stages").and_then(toml::Value::as_table);
    Ok(names
        .into_iter()
        .filter_map(|(_, name)| {
            let body = stages?.get(&name)?.as_table()?;
            Some(StageOutline {
                kind: body.get("kind").and_then(toml::Value::as_str).map(str::to_owned),
                params: body
                    .get("params")
                    .and_then(toml::Value::as_table)
                    .cloned()
                    .unwrap_or_default(),
                name,
            })
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stages_come_in_file_order_with_their_kind_and_params() {
        let text = r#"
[pipeline]
name = "x"
[stages.zeta]
kind = "sensor-bridge"
[stages.zeta.params]
clock = "realtime"
rate_hz = 15.0
[stages.alpha]
kind = "policy"
[stages.mid]
params = { a = 1 }
"#;
        let stages = outline(text).unwrap();
        let names: Vec<&str> = stages.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["zeta", "alpha", "mid"]);
        assert_eq!(stages[0].kind.as_deref(), Some("sensor-bridge"));
        assert_eq!(stages[0].params["rate_hz"].as_float(), Some(15.0));
        assert_eq!(stages[1].params, toml::Table::new());
        assert_eq!(stages[2].kind, None);
        assert_eq!(stages[2].params["a"].as_integer(), Some(1));
        assert!(outline("[stages\n").is_err());
        assert_eq!(outline("x = 1").unwrap(), []);
    }
}

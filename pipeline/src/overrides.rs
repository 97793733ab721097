//! Parameters set on the command line over the pipeline file's: `--set stage.key=value`.
//!
//! An override gets exactly the checks the same value gets in the file ([`ParamOverride::check`]);
//! [`Pipeline::with_overrides`] is the pipeline the stages then run, the one place the
//! overrides are applied.

use crate::diagnostics::Diagnostics;
use crate::model::Pipeline;

/// One parameter of one stage set from outside the pipeline file (`--set stage.key=value`,
/// a TOML value): checked as the file's value would be, it takes the file's place in the
/// configuration the stage receives.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamOverride {
    /// The stage's name.
    pub stage: String,
    /// The parameter.
    pub key: String,
    /// Its value.
    pub value: toml::Value,
}

impl ParamOverride {
    /// Parses `stage.key=value`; a value that is not valid TOML is taken as a string.
    pub fn parse(text: &str) -> Result<ParamOverride, String> {
        let (path, value) = text
            .split_once('=')
            .ok_or_else(|| format!("`{text}`: expected stage.key=value"))?;
        let (stage, key) = path
            .trim()
            .split_once('.')
            .filter(|(s, k)| !s.is_empty() && !k.is_empty())
            .ok_or_else(|| format!("`{text}`: expected stage.key=value"))?;
        Ok(ParamOverride {
            stage: stage.to_owned(),
            key: key.to_owned(),
            value: parse_toml_value(value.trim()),
        })
    }

    /// Checks the override as the same value in the pipeline file would be checked: a stage
    /// of `pipeline`, a parameter of its kind (any, for a custom stage), a value its checks
    /// accept (type, range, allowed values, an existing file), with the file's messages and
    /// hints. The value becomes the one the stage receives (a relative path resolved against
    /// the pipeline file's directory, as the file's own).
    pub fn check(&mut self, pipeline: &Pipeline) -> Result<(), Diagnostics> {
        self.value = crate::validate::check_override(pipeline, &self.stage, &self.key, &self.value)?;
        Ok(())
    }
}

/// `stage.key=value`, the value in TOML: what [`ParamOverride::parse`] reads back.
impl std::fmt::Display for ParamOverride {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}.{}={}", self.stage, self.key, self.value)
    }
}

/// `text` as a TOML value (`3`, `true`, `"x"`, `[1, 2]`), or as a string when it is none.
pub fn parse_toml_value(text: &str) -> toml::Value {
    format!("v = {text}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(text.to_owned()))
}

impl Pipeline {
    /// This pipeline with `overrides` checked ([`ParamOverride::check`]) and set in their
    /// stages' parameters, later ones over earlier ones; the first refused override is the
    /// error.
    pub fn with_overrides(&self, overrides: &[ParamOverride]) -> Result<Pipeline, Diagnostics> {
        let mut resolved = self.clone();
        for o in overrides {
            let mut o = o.clone();
            o.check(self)?;
            let index = self
                .stage(&o.stage)
                .map(|s| s.index)
                .expect("checked: the stage exists");
            resolved.stages[index].params.insert(o.key, o.value);
        }
        // (then the rule across each overridden stage's parameters, on what they resolve to,
        // said at the stage's last override)
        for (i, o) in overrides.iter().enumerate() {
            let last = !overrides[i + 1..].iter().any(|later| later.stage == o.stage);
            let stage = resolved.stage(&o.stage).expect("checked: the stage exists");
            if let (true, Some(spec)) = (last, stage.spec) {
                let place = format!("--set {}.{}", o.stage, o.key);
                crate::validate::check_together(spec, &o.stage, &stage.params, &place)?;
            }
        }
        Ok(resolved)
    }
}

#[cfg(test)]
mod tests {
    use std::path::{Path, PathBuf};

    use super::*;
    use crate::ProblemKind;

    fn default_file() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../pipelines/default.toml")
    }

    #[test]
    fn an_override_prints_as_it_is_parsed() {
        for text in [
            "policy.budget_ms=4",
            "policy.method=\"frontier\"",
            "valuemap.radii_m=[0.2, 0.5]",
        ] {
            let o = ParamOverride::parse(text).unwrap();
            assert_eq!(
                ParamOverride::parse(&o.to_string()).unwrap(),
                o,
                "{text} printed as {o}"
            );
        }
    }

    fn check(pipeline: &Pipeline, text: &str) -> Result<toml::Value, Diagnostics> {
        let mut o = ParamOverride::parse(text).unwrap();
        o.check(pipeline).map(|()| o.value)
    }

    /// The one problem of the default file with its policy's line of the same key (or its
    /// `gamma` line, for a key it does not have) replaced by `line`.
    fn file_problem(line: &str) -> crate::Problem {
        let text = std::fs::read_to_string(default_file()).unwrap();
        let key = line.split(' ').next().unwrap();
        let policy = text.find("[stages.policy.params]").unwrap();
        let old = [key, "gamma"]
            .iter()
            .find_map(|k| {
                let start = policy + text[policy..].find(&format!("\n{k} = "))? + 1;
                Some(start..start + text[start..].find('\n').unwrap())
            })
            .unwrap();
        let text = format!("{}{line}{}", &text[..old.start], &text[old.end..]);
        let diagnostics = crate::parse(&text, default_file()).unwrap_err();
        assert_eq!(diagnostics.len(), 1, "{}", diagnostics.render(false));
        diagnostics.problems()[0].clone()
    }

    /// `--set` gets exactly the problem the file gets for the same value (kind, message,
    /// hint), one kind of error at a time; only the place differs.
    #[test]
    fn an_override_gets_the_file_s_errors() {
        let pipeline = crate::load(default_file()).unwrap();
        for (set, line, kind) in [
            ("policy.gamma=1.5", "gamma = 1.5", ProblemKind::OutOfRange),
            (
                "policy.gamma=\"high\"",
                "gamma = \"high\"",
                ProblemKind::WrongType,
            ),
            ("policy.gama=0.5", "gama = 0.5", ProblemKind::UnknownKey),
            (
                "policy.method=\"greedyy\"",
                "method = \"greedyy\"",
                ProblemKind::InvalidValue,
            ),
        ] {
            let from_file = file_problem(line);
            let diagnostics = check(&pipeline, set).unwrap_err();
            assert_eq!(diagnostics.len(), 1, "{set}");
            let from_set = &diagnostics.problems()[0];
            assert_eq!(from_set.kind(), kind, "{set}: {}", diagnostics.render(false));
            assert_eq!(from_file.kind(), kind, "{line}");
            assert_eq!(from_set.message(), from_file.message(), "{set}");
            assert_eq!(from_set.hint(), from_file.hint(), "{set}");
            let shown = diagnostics.render(false);
            let name = set.split('=').next().unwrap();
            assert!(shown.contains(&format!("--set {name}")), "{shown}");
        }
        // A stage the file does not have: named, with the nearest one.
        let diagnostics = check(&pipeline, "polcy.gamma=0.9").unwrap_err();
        let problem = &diagnostics.problems()[0];
        assert_eq!(problem.kind(), ProblemKind::UnknownStage);
        assert!(
            problem.message().contains("no stage `polcy`"),
            "{}",
            problem.message()
        );
        assert_eq!(problem.hint(), Some("did you mean `policy`?"));
    }

    /// The value the stage gets is the file's conversion of it.
    #[test]
    fn an_accepted_override_is_converted_as_in_the_file() {
        let pipeline = crate::load(default_file()).unwrap();
        let value = |text: &str| check(&pipeline, text).unwrap();
        assert_eq!(value("policy.gamma=0.9"), toml::Value::Float(0.9));
        // An integer where a float is asked for becomes a float.
        assert_eq!(value("sensor.slip=0"), toml::Value::Float(0.0));
        assert_eq!(
            value("policy.method=greedy"),
            toml::Value::String("greedy".into())
        );
        // A path must exist, relative to the pipeline file, and reaches the stage resolved.
        let missing = check(&pipeline, "policy.weights=\"models/nosuch.json\"").unwrap_err();
        assert!(missing.render(false).contains("does not exist"));
        let resolved = value("policy.weights=\"models/weights-maxent.json\"");
        let resolved = PathBuf::from(resolved.as_str().unwrap());
        assert!(resolved.is_absolute() && resolved.ends_with("pipelines/models/weights-maxent.json"));
    }

    #[test]
    fn the_resolved_pipeline_carries_the_overrides_and_refuses_a_bad_one() {
        let pipeline = crate::load(default_file()).unwrap();
        let sets: Vec<ParamOverride> = ["policy.gamma=0.9", "sensor.slip=0", "policy.gamma=0.8"]
            .iter()
            .map(|t| ParamOverride::parse(t).unwrap())
            .collect();
        let resolved = pipeline.with_overrides(&sets).unwrap();
        let policy = resolved.stage("policy").unwrap();
        assert_eq!(
            policy.params["gamma"],
            toml::Value::Float(0.8),
            "the later one wins"
        );
        assert_eq!(
            resolved.stage("sensor").unwrap().params["slip"],
            toml::Value::Float(0.0)
        );
        assert_eq!(
            pipeline.stage("policy").unwrap().params["gamma"],
            toml::Value::Float(0.95)
        );
        let bad = [ParamOverride::parse("policy.gamma=2").unwrap()];
        assert_eq!(
            pipeline.with_overrides(&bad).unwrap_err().problems()[0].kind(),
            ProblemKind::OutOfRange
        );
    }
}

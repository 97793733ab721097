//! Reading a pipeline file: TOML with spans → every problem, located, or a [`Pipeline`].
//!
//! The walk reports every problem it finds rather than stopping at the first. When the file
//! has TOML syntax errors, the parser's best-effort recovery is still checked key by key
//! (unknown keys, types, values, paths), but the checks that need the whole file (missing
//! keys and inputs, connections between stages) are skipped: a truncated document would make
//! them report problems that are not there.

use std::collections::{HashMap, HashSet};
use std::fs;
use std::ops::Range;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};

use toml::Spanned;
use toml::de::{DeString, DeTable, DeValue};

pub(crate) mod hosts;

use crate::diagnostics::{Collector, Diagnostics, ProblemKind, suggestion};
use crate::kinds::{self, KindSpec, ParamType};
use crate::model::{
    DEFAULT_MAX_STEPS, DEFAULT_SEED, DEFAULT_WALL_TIME_S, MAX_QUEUE, MAX_RESTARTS_LIMIT, MAX_STAGES,
    Pipeline, Restart, RestartPolicy, Stage, StageInput, StageOutput,
};

type Key<'i> = Spanned<DeString<'i>>;
type Val<'i> = Spanned<DeValue<'i>>;

const TOP_KEYS: &[&str] = &["pipeline", "hosts", "stages"];
const PIPELINE_KEYS: &[&str] = &["name", "description", "max_steps", "wall_time_s", "seed"];
const STAGE_KEYS: &[&str] = &[
    "kind",
    "host",
    "binary",
    "restart",
    "max_restarts",
    "backoff_ms",
    "busy_poll",
    "debug_delay_ms",
    "params",
    "inputs",
    "outputs",
];
const INPUT_KEYS: &[&str] = &["from", "queue"];

/// Every key the file format itself knows, in `[pipeline]`, a stage's table and an input's
/// (not the kinds' parameters): for tools that write or mutate pipeline files.
pub fn file_keys() -> impl Iterator<Item = &'static str> {
    PIPELINE_KEYS
        .iter()
        .chain(STAGE_KEYS)
        .chain(INPUT_KEYS)
        .chain(hosts::HOST_KEYS)
        .copied()
}
/// Longest stage or output name.
const MAX_NAME_LEN: usize = 48;

/// Reads and validates the pipeline file at `path`.
pub(crate) fn load(path: &Path) -> Result<Pipeline, Diagnostics> {
    let display = path.display().to_string();
    match fs::read(path) {
        Ok(bytes) => match String::from_utf8(bytes) {
            Ok(text) => parse(&text, path),
            Err(error) => {
                // Located at the first byte that is not UTF-8 (in the text as far as it reads).
                let at = error.utf8_error().valid_up_to();
                let text = String::from_utf8_lossy(error.as_bytes()).into_owned();
                let mut collector = Collector::new(&display, &text);
                collector.report(
                    ProblemKind::Syntax,
                    at..at + 1,
                    format!("the file is not UTF-8 text: byte {at} is not valid UTF-8"),
                    "not UTF-8",
                    Some("a pipeline file is TOML, which is UTF-8".to_owned()),
                );
                Err(collector.finish().expect("one problem was reported"))
            }
        },
        Err(error) => {
            let mut collector = Collector::new(&display, "");
            collector.report_file(ProblemKind::Io, format!("cannot read pipeline file: {error}"));
            Err(collector.finish().expect("one problem was reported"))
        }
    }
}

/// Validates `text` as the pipeline file at `path`.
pub(crate) fn parse(text: &str, path: &Path) -> Result<Pipeline, Diagnostics> {
    let display = path.display().to_string();
    let absolute = fs::canonicalize(path)
        .or_else(|_| std::path::absolute(path))
        .unwrap_or_else(|_| path.to_path_buf());
    let dir = absolute
        .parent()
        .map_or_else(|| PathBuf::from("/"), Path::to_path_buf);
    let mut v = Validator {
        c: Collector::new(&display, text),
        dir,
        complete: true,
    };
    let (root, errors) = DeTable::parse_recoverable(text);
    for error in errors {
        v.complete = false;
        let span = error.span().unwrap_or(0..0);
        let mut message = error.message().trim().to_owned();
        if message == "duplicate key"
            && let Some(key) = text.get(span.clone()).filter(|k| !k.is_empty())
        {
            message = format!("duplicate key `{key}`");
        }
        let kind = if message.starts_with("duplicate") {
            ProblemKind::Duplicate
        } else {
            ProblemKind::Syntax
        };
        let label = if kind == ProblemKind::Duplicate {
            "defined again here"
        } else {
            "here"
        };
        v.c.report(kind, span, format!("TOML: {message}"), label, None);
    }
    let parts = v.document(root.get_ref());
    match (v.c.has_problems(), parts) {
        (false, Some(pipeline)) => Ok(Pipeline {
            path: absolute,
            ..pipeline
        }),
        _ => Err(v.c.finish().expect("problems were reported")),
    }
}

/// Checks `value` for parameter `key` of stage `stage` of `pipeline` with the checks the same
/// value in the pipeline file gets: the stage must exist, its kind must have the parameter
/// (a custom stage's parameters are free-form), and the value must pass the parameter's
/// checks (type, range, allowed values, a path that must exist), with the file's hints. As
/// given on the command line, the diagnostics point into `key = value` of
/// `--set stage.key=value`. Returns the value as the stage receives it (a float for an
/// integer where a float is asked for, a path resolved against the file's directory).
pub(crate) fn check_override(
    pipeline: &Pipeline,
    stage: &str,
    key: &str,
    value: &toml::Value,
) -> Result<toml::Value, Diagnostics> {
    let place = format!("--set {stage}.{key}");
    let bare = !key.is_empty()
        && key
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    let text = match bare {
        true => format!("{key} = {value}"),
        false => format!("{} = {value}", toml::Value::String(key.to_owned())),
    };
    let mut v = Validator {
        c: Collector::new(&place, &text),
        dir: pipeline.dir().to_path_buf(),
        complete: true,
    };
    let (root, _) = DeTable::parse_recoverable(&text);
    let Some((found_key, found)) = entries(root.get_ref()).into_iter().next() else {
        v.c.report_file(ProblemKind::Syntax, format!("{place}: not a TOML value"));
        return Err(v.c.finish().expect("a problem was reported"));
    };
    // (the file's own words for the place: the messages are the file's, the "file" is --set)
    let params_place = format!("[stages.{stage}.params]");
    let Some(target) = pipeline.stage(stage) else {
        let names: Vec<&str> = pipeline.stages.iter().map(|s| s.name.as_str()).collect();
        let hint = suggestion(stage, names.iter().copied())
            .unwrap_or_else(|| format!("stages: {}", quoted_list(&names)));
        v.c.report_whole(
            ProblemKind::UnknownStage,
            format!("{place}: no stage `{stage}`"),
            Some(hint),
        );
        return Err(v.c.finish().expect("a problem was reported"));
    };
    let converted = match target.spec {
        None => Some(value.clone()),
        Some(spec) => match spec.param(key) {
            None => {
                let known: Vec<&str> = spec.params.iter().map(|p| p.name).collect();
                v.unknown_key(found_key, &params_place, &known);
                None
            }
            Some(param) => v.param(key, param.ty, &params_place, found),
        },
    };
    match (v.c.has_problems(), converted) {
        (false, Some(value)) => Ok(value),
        _ => {
            if !v.c.has_problems() {
                v.c.report_file(ProblemKind::Syntax, format!("{place}: not a TOML value"));
            }
            Err(v.c.finish().expect("a problem was reported"))
        }
    }
}

/// The rule across stage `stage`'s parameters ([`KindSpec::together`]) on its parameters
/// after the overrides `place` (`--set stage.key`, the last one given for the stage).
pub(crate) fn check_together(
    spec: &KindSpec,
    stage: &str,
    params: &toml::Table,
    place: &str,
) -> Result<(), Diagnostics> {
    let Some(together) = spec.together else {
        return Ok(());
    };
    let Err((key, message)) = together(params) else {
        return Ok(());
    };
    let mut c = Collector::new(place, "");
    c.report_whole(
        ProblemKind::InvalidValue,
        format!("{place}: `{key}` in [stages.{stage}.params]: {message}"),
        None,
    );
    Err(c.finish().expect("a problem was reported"))
}

/// A stage as read from its table, before the connections between stages are checked.
struct RawStage {
    name: String,
    table_span: Range<usize>,
    kind: Option<String>,
    spec: Option<&'static KindSpec>,
    /// The outputs, if the kind is known (built-in, or custom with valid `outputs`).
    outputs: Option<Vec<StageOutput>>,
    binary: Option<PathBuf>,
    restart: RestartPolicy,
    busy_poll: bool,
    debug_delay_ms: u64,
    /// `host`, and where its value is.
    host: Option<(String, Range<usize>)>,
    params: toml::Table,
    inputs: Vec<RawInput>,
    /// Input names given in the file, whether or not they could be read.
    mentioned_inputs: HashSet<String>,
    inputs_span: Option<Range<usize>>,
}

struct RawInput {
    name: String,
    from_stage: String,
    from_output: String,
    from_span: Range<usize>,
    queue: Option<u32>,
    /// The type the kind expects (None for a custom kind).
    expects: Option<&'static str>,
    /// Set when the connection is resolved: the source stage's index and output type.
    source: Option<(usize, String)>,
}

struct Validator {
    c: Collector,
    dir: PathBuf,
    /// False when the file has syntax errors: checks for missing things are skipped.
    complete: bool,
}

/// The entries of a table in file order (the map itself is sorted by key).
fn entries<'a, 'i>(table: &'a DeTable<'i>) -> Vec<(&'a Key<'i>, &'a Val<'i>)> {
    let mut entries: Vec<_> = table.iter().collect();
    entries.sort_by_key(|(k, _)| k.span().start);
    entries
}

fn type_of(value: &DeValue<'_>) -> &'static str {
    match value {
        DeValue::String(_) => "string",
        DeValue::Integer(_) => "integer",
        DeValue::Float(_) => "float",
        DeValue::Boolean(_) => "boolean",
        DeValue::Datetime(_) => "datetime",
        DeValue::Array(_) => "array",
        DeValue::Table(_) => "table",
    }
}

fn one_of(values: &[&str]) -> String {
    let quoted: Vec<String> = values.iter().map(|v| format!("`{v}`")).collect();
    format!("expected one of {}", quoted.join(", "))
}

fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= MAX_NAME_LEN
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

impl Validator {
    fn document(&mut self, root: &DeTable<'_>) -> Option<Pipeline> {
        let mut header = None;
        let mut stages = None;
        let mut hosts = Vec::new();
        let mut saw = HashSet::new();
        for (key, value) in entries(root) {
            saw.insert(key.get_ref().as_ref());
            match key.get_ref().as_ref() {
                "pipeline" => header = self.table(key, value, "the top level").map(|t| (t, value.span())),
                "stages" => stages = self.table(key, value, "the top level").map(|t| (t, value.span())),
                "hosts" => {
                    if let Some(table) = self.table(key, value, "the top level") {
                        hosts = self.hosts(table);
                    }
                }
                _ => self.unknown_key(key, "the top level", TOP_KEYS),
            }
        }
        if self.complete && !saw.contains("pipeline") {
            self.c.report(
                ProblemKind::MissingKey,
                0..0,
                "missing [pipeline] table",
                "expected [pipeline] with `name = \"...\"`",
                None,
            );
        }
        if self.complete && !saw.contains("stages") {
            self.c.report(
                ProblemKind::MissingKey,
                0..0,
                "missing [stages.NAME] tables: a pipeline needs at least one stage",
                "no stages",
                None,
            );
        }
        let header = header.and_then(|(table, span)| self.header(table, span));
        let stages = stages.map(|(table, span)| self.stages(table, span, &hosts));
        let (header, stages) = (header?, stages?);
        let by_name = stages.iter().map(|s| (s.name.clone(), s.index)).collect();
        Some(Pipeline {
            stages,
            hosts: hosts.into_iter().map(|(host, _)| host).collect(),
            by_name,
            ..header
        })
    }

    // ----- the [pipeline] table -----

    fn header(&mut self, table: &DeTable<'_>, span: Range<usize>) -> Option<Pipeline> {
        const WHERE: &str = "[pipeline]";
        let mut name = None;
        let mut description = None;
        let mut max_steps = DEFAULT_MAX_STEPS;
        let mut wall_time_s = DEFAULT_WALL_TIME_S;
        let mut seed = DEFAULT_SEED;
        let mut ok = true;
        for (key, value) in entries(table) {
            let k = key.get_ref().as_ref();
            match k {
                "name" => match self.string(k, WHERE, value) {
                    Some("") => {
                        ok = false;
                        self.c.report(
                            ProblemKind::InvalidValue,
                            value.span(),
                            "empty `name` in [pipeline]",
                            "empty",
                            None,
                        );
                    }
                    Some(s) => name = Some(s.to_owned()),
                    None => ok = false,
                },
                "description" => match self.string(k, WHERE, value) {
                    Some(s) => description = Some(s.to_owned()),
                    None => ok = false,
                },
                "max_steps" => match self.int_in(k, WHERE, value, 1, i64::MAX) {
                    Some(n) => max_steps = n as u64,
                    None => ok = false,
                },
                "wall_time_s" => match self.float(k, WHERE, value) {
                    Some(s) if s.is_finite() && s > 0.0 => wall_time_s = s,
                    Some(s) => {
                        ok = false;
                        self.out_of_range(k, WHERE, value, &s.to_string(), "a finite number > 0");
                    }
                    None => ok = false,
                },
                "seed" => match self.int_in(k, WHERE, value, 0, i64::MAX) {
                    Some(n) => seed = n as u64,
                    None => ok = false,
                },
                _ => {
                    ok = false;
                    self.unknown_key(key, WHERE, PIPELINE_KEYS);
                }
            }
        }
        if name.is_none() && ok && self.complete {
            self.c.report(
                ProblemKind::MissingKey,
                span,
                "missing `name` in [pipeline]",
                "this table needs `name = \"...\"`",
                None,
            );
        }
        Some(Pipeline {
            path: PathBuf::new(),
            name: name?,
            description,
            max_steps,
            wall_time_s,
            seed,
            stages: Vec::new(),
            hosts: Vec::new(),
            by_name: HashMap::new(),
        })
        .filter(|_| ok)
    }

    // ----- the [stages.*] tables -----

    fn stages(
        &mut self,
        table: &DeTable<'_>,
        span: Range<usize>,
        hosts: &[(crate::model::Host, Range<usize>)],
    ) -> Vec<Stage> {
        let mut raw = Vec::new();
        let all = entries(table);
        if all.len() > MAX_STAGES {
            // Reported at the first stage past the limit; the rest are still checked.
            self.c.report(
                ProblemKind::OutOfRange,
                all[MAX_STAGES].0.span(),
                format!(
                    "{} stages, more than a pipeline may have ({MAX_STAGES})",
                    all.len()
                ),
                "one too many",
                Some("each stage is an OS process with its own iceoryx2 node".to_owned()),
            );
        }
        for (key, value) in all {
            let name = key.get_ref().as_ref();
            if !valid_name(name) {
                self.c.report(
                    ProblemKind::InvalidName,
                    key.span(),
                    format!("invalid stage name `{name}`"),
                    "invalid name",
                    Some(format!(
                        "use 1 to {MAX_NAME_LEN} ASCII letters, digits, `_` and `-`: the name is part of \
                         iceoryx2 service names such as `{{stage}}.stats`"
                    )),
                );
            }
            let place = format!("[stages.{name}]");
            if let Some(body) = self.table(key, value, "[stages]") {
                raw.push(self.stage(name, value.span(), body, &place));
            }
        }
        if raw.is_empty() && self.complete && table.is_empty() {
            self.c.report(
                ProblemKind::MissingKey,
                span,
                "no stages in [stages]: a pipeline needs at least one stage",
                "empty",
                None,
            );
        }
        if self.complete {
            self.connections(&mut raw);
            self.placement(&raw, hosts);
        }
        raw.into_iter()
            .enumerate()
            .map(|(index, s)| finish_stage(index, s))
            .collect()
    }

    fn stage(&mut self, name: &str, table_span: Range<usize>, body: &DeTable<'_>, place: &str) -> RawStage {
        let mut s = RawStage {
            name: name.to_owned(),
            table_span: table_span.clone(),
            kind: None,
            spec: None,
            outputs: None,
            binary: None,
            restart: RestartPolicy::default(),
            busy_poll: false,
            debug_delay_ms: 0,
            host: None,
            params: toml::Table::new(),
            inputs: Vec::new(),
            mentioned_inputs: HashSet::new(),
            inputs_span: None,
        };
        let has_binary = body.get("binary").is_some();
        let has_outputs = body.get("outputs").is_some();
        // The kind first: params and inputs are checked against it.
        let mut kind_known = false;
        match body.get("kind") {
            Some(value) => {
                if let Some(kind) = self.string("kind", place, value) {
                    s.kind = Some(kind.to_owned());
                    if let Some(spec) = kinds::kind(kind) {
                        s.spec = Some(spec);
                        kind_known = true;
                    } else if has_binary && has_outputs {
                        kind_known = true; // a custom kind
                    } else {
                        let names = kinds::KINDS.iter().map(|k| k.name);
                        let custom = "a custom kind needs `binary` and `outputs`";
                        let hint = match suggestion(kind, names) {
                            Some(s) => format!("{s} {custom}"),
                            None => {
                                let all: Vec<&str> = kinds::KINDS.iter().map(|k| k.name).collect();
                                format!("built-in kinds: {}; {custom}", all.join(", "))
                            }
                        };
                        self.c.report(
                            ProblemKind::UnknownKind,
                            value.span(),
                            format!("unknown stage kind `{kind}` in {place}"),
                            "unknown kind",
                            Some(hint),
                        );
                    }
                }
            }
            None => {
                if self.complete {
                    let all: Vec<&str> = kinds::KINDS.iter().map(|k| k.name).collect();
                    self.c.report(
                        ProblemKind::MissingKey,
                        table_span,
                        format!("missing `kind` in {place}"),
                        "this stage needs `kind`",
                        Some(one_of(&all)),
                    );
                }
            }
        }
        if let Some(spec) = s.spec {
            let mut outputs: Vec<StageOutput> = spec
                .outputs
                .iter()
                .map(|o| StageOutput {
                    name: o.name.to_owned(),
                    type_name: o.type_name.to_owned(),
                })
                .collect();
            outputs.push(stats_output());
            s.outputs = Some(outputs);
        }
        for (key, value) in entries(body) {
            let k = key.get_ref().as_ref();
            match k {
                "kind" => {}
                "host" => {
                    if let Some(host) = self.string(k, place, value) {
                        s.host = Some((host.to_owned(), value.span()));
                    }
                }
                "binary" => s.binary = self.binary(place, value),
                "restart" => {
                    if let Some(text) = self.string(k, place, value) {
                        match Restart::from_name(text) {
                            Some(mode) => s.restart.mode = mode,
                            None => self.invalid_enum(k, place, value, text, &Restart::NAMES),
                        }
                    }
                }
                "max_restarts" => {
                    if let Some(n) = self.int_in(k, place, value, 0, i64::from(MAX_RESTARTS_LIMIT)) {
                        s.restart.max_restarts = n as u32;
                    }
                }
                "backoff_ms" => {
                    let max = crate::model::MAX_BACKOFF.as_millis() as i64;
                    if let Some(n) = self.int_in(k, place, value, 0, max) {
                        s.restart.backoff_ms = n as u64;
                    }
                }
                "busy_poll" => match value.get_ref() {
                    DeValue::Boolean(b) => s.busy_poll = *b,
                    _ => self.wrong_type(k, place, value, "boolean"),
                },
                "debug_delay_ms" => {
                    let max = crate::model::MAX_DEBUG_DELAY_MS as i64;
                    if let Some(n) = self.int_in(k, place, value, 0, max) {
                        s.debug_delay_ms = n as u64;
                    }
                }
                "params" => {
                    let params_place = format!("[stages.{name}.params]");
                    if let Some(table) = self.table(key, value, place) {
                        s.params = self.params(s.spec, table, &params_place);
                    }
                }
                "inputs" => {
                    let inputs_place = format!("[stages.{name}.inputs]");
                    if let Some(table) = self.table(key, value, place) {
                        s.inputs_span = Some(value.span());
                        self.inputs(&mut s, table, &inputs_place);
                    }
                }
                "outputs" => {
                    if let Some(spec) = s.spec {
                        let names: Vec<&str> = spec.outputs.iter().map(|o| o.name).collect();
                        self.c.report(
                            ProblemKind::UnknownKey,
                            key.span(),
                            format!(
                                "`outputs` in {place}: kind `{}` has fixed outputs ({}, stats)",
                                spec.name,
                                names.join(", ")
                            ),
                            "not allowed for a built-in kind",
                            Some("only a custom kind (with `binary`) declares its outputs".into()),
                        );
                    } else {
                        let outputs_place = format!("[stages.{name}.outputs]");
                        if let Some(table) = self.table(key, value, place) {
                            let outputs = self.custom_outputs(table, &outputs_place);
                            if kind_known {
                                s.outputs = outputs;
                            }
                        }
                    }
                }
                _ => self.unknown_key(key, place, STAGE_KEYS),
            }
        }
        if let (Some(spec), true) = (s.spec, self.complete) {
            self.param_rules(spec, &s.params, body, &s.table_span, name);
        }
        s
    }

    /// The kind's rule across its parameters ([`KindSpec::together`]), once each parameter
    /// passed its own check: the problem at the blamed key's value.
    fn together(
        &mut self,
        spec: &KindSpec,
        params: &toml::Table,
        body: &DeTable<'_>,
        span: Range<usize>,
        name: &str,
    ) {
        let Some(together) = spec.together else { return };
        if self.c.has_problems() {
            return;
        }
        if let Err((key, message)) = together(params) {
            let raw = body.get("params").and_then(|v| v.get_ref().as_table());
            let span = raw.and_then(|t| t.get(key)).map_or(span, |v| v.span());
            self.c.report(
                ProblemKind::InvalidValue,
                span,
                format!("`{key}` in [stages.{name}.params]: {message}"),
                "refused with the other parameters",
                None,
            );
        }
    }

    fn binary(&mut self, place: &str, value: &Val<'_>) -> Option<PathBuf> {
        let raw = self.string("binary", place, value)?;
        let resolved = normalize(&self.dir.join(raw));
        let problem = match fs::metadata(&resolved) {
            Err(error) if error.kind() == std::io::ErrorKind::NotFound => Some("does not exist".to_owned()),
            Err(error) => Some(format!("cannot be used: {error}")),
            Ok(meta) if meta.is_dir() => Some("is a directory, not an executable".to_owned()),
            Ok(meta) if meta.permissions().mode() & 0o111 == 0 => Some("is not executable".to_owned()),
            Ok(_) => None,
        };
        match problem {
            Some(what) => {
                self.c.report(
                    ProblemKind::BadPath,
                    value.span(),
                    format!("`binary` `{raw}` in {place} {what}"),
                    what,
                    Some(format!(
                        "resolved to {}; relative paths are relative to the pipeline file's directory",
                        resolved.display()
                    )),
                );
                None
            }
            None => Some(resolved),
        }
    }

    fn params(&mut self, spec: Option<&'static KindSpec>, table: &DeTable<'_>, place: &str) -> toml::Table {
        let mut params = toml::Table::new();
        for (key, value) in entries(table) {
            let k = key.get_ref().as_ref();
            let converted = match spec {
                None => self.convert(value),
                Some(spec) => match spec.param(k) {
                    None => {
                        self.unknown_key(
                            key,
                            place,
                            &spec.params.iter().map(|p| p.name).collect::<Vec<_>>(),
                        );
                        None
                    }
                    Some(param) => self.param(k, param.ty, place, value),
                },
            };
            if let Some(v) = converted {
                params.insert(k.to_owned(), v);
            }
        }
        params
    }

    fn param(&mut self, key: &str, ty: ParamType, place: &str, value: &Val<'_>) -> Option<toml::Value> {
        match ty {
            ParamType::Enum(allowed) => {
                let text = self.string(key, place, value)?;
                if allowed.contains(&text) {
                    Some(toml::Value::String(text.to_owned()))
                } else {
                    self.invalid_enum(key, place, value, text, allowed);
                    None
                }
            }
            ParamType::Integer { min, max } => {
                self.int_in(key, place, value, min, max).map(toml::Value::Integer)
            }
            ParamType::Float(range) => {
                let x = self.float(key, place, value)?;
                if range.contains(x) {
                    Some(toml::Value::Float(x))
                } else {
                    self.out_of_range(key, place, value, &x.to_string(), &range.to_string());
                    None
                }
            }
            ParamType::FloatArray {
                range,
                min_len,
                max_len,
            } => {
                let DeValue::Array(items) = value.get_ref() else {
                    self.wrong_type(key, place, value, "array of floats");
                    return None;
                };
                let mut out = Vec::new();
                let mut ok = true;
                for item in items.iter() {
                    match self.float(key, place, item) {
                        Some(x) if range.contains(x) => out.push(toml::Value::Float(x)),
                        Some(x) => {
                            ok = false;
                            self.out_of_range(key, place, item, &x.to_string(), &range.to_string());
                        }
                        None => ok = false,
                    }
                }
                if !(min_len..=max_len).contains(&items.len()) {
                    ok = false;
                    self.c.report(
                        ProblemKind::OutOfRange,
                        value.span(),
                        format!("`{key}` in {place} has {} elements", items.len()),
                        "wrong length",
                        Some(format!("allowed: {min_len} to {max_len} elements")),
                    );
                }
                ok.then_some(toml::Value::Array(out))
            }
            ParamType::Bool => match value.get_ref() {
                DeValue::Boolean(b) => Some(toml::Value::Boolean(*b)),
                _ => {
                    self.wrong_type(key, place, value, "boolean");
                    None
                }
            },
            ParamType::StringArray => {
                let DeValue::Array(items) = value.get_ref() else {
                    self.wrong_type(key, place, value, "array of strings");
                    return None;
                };
                let strings: Vec<_> = items.iter().map(|item| self.string(key, place, item)).collect();
                strings
                    .into_iter()
                    .map(|s| s.map(|s| toml::Value::String(s.to_owned())))
                    .collect::<Option<Vec<_>>>()
                    .map(toml::Value::Array)
            }
            ParamType::String => self
                .string(key, place, value)
                .map(|s| toml::Value::String(s.to_owned())),
            ParamType::Path { must_exist } => {
                let raw = self.string(key, place, value)?;
                let resolved = normalize(&self.dir.join(raw));
                if must_exist && !self.readable_file(key, place, value, raw, &resolved) {
                    return None;
                }
                Some(toml::Value::String(resolved.to_string_lossy().into_owned()))
            }
        }
    }

    /// Whether `resolved` is a readable file; reports why not.
    fn readable_file(&mut self, key: &str, place: &str, value: &Val<'_>, raw: &str, resolved: &Path) -> bool {
        let problem = match fs::metadata(resolved) {
            Err(error) if error.kind() == std::io::ErrorKind::NotFound => Some("does not exist".to_owned()),
            Err(error) => Some(format!("cannot be read: {error}")),
            Ok(meta) if meta.is_dir() => Some("is a directory, not a file".to_owned()),
            Ok(_) => match fs::File::open(resolved) {
                Ok(_) => None,
                Err(error) => Some(format!("cannot be read: {error}")),
            },
        };
        let Some(what) = problem else { return true };
        self.c.report(
            ProblemKind::BadPath,
            value.span(),
            format!("`{key}` file `{raw}` in {place} {what}"),
            what,
            Some(format!(
                "resolved to {}; relative paths are relative to the pipeline file's directory",
                resolved.display()
            )),
        );
        false
    }

    /// The kind's rules over a stage's parameters as a whole: those required unless another
    /// has a value, then the rule across them ([`Validator::together`]).
    fn param_rules(
        &mut self,
        spec: &KindSpec,
        params: &toml::Table,
        body: &DeTable<'_>,
        table_span: &Range<usize>,
        name: &str,
    ) {
        let raw_params = body.get("params").and_then(|v| v.get_ref().as_table());
        let span = body
            .get("params")
            .map_or_else(|| table_span.clone(), |v| v.span());
        for &(required, other, values) in spec.required_unless {
            let given = raw_params.is_some_and(|t| t.get(required).is_some());
            let other_given = raw_params.is_some_and(|t| t.get(other).is_some());
            let other_value = params.get(other).and_then(toml::Value::as_str);
            // An `other` that was given but is invalid has been reported already.
            if given
                || (other_given && other_value.is_none())
                || other_value.is_some_and(|v| values.contains(&v))
            {
                continue;
            }
            self.c.report(
                ProblemKind::MissingKey,
                span.clone(),
                format!("missing `{required}` in [stages.{name}.params]"),
                format!("needs `{required}`"),
                Some(format!(
                    "required unless {other} is one of {}",
                    values
                        .iter()
                        .map(|v| format!("\"{v}\""))
                        .collect::<Vec<_>>()
                        .join(", ")
                )),
            );
        }
        self.together(spec, params, body, span, name);
    }

    fn inputs(&mut self, s: &mut RawStage, table: &DeTable<'_>, place: &str) {
        for (key, value) in entries(table) {
            let name = key.get_ref().as_ref();
            s.mentioned_inputs.insert(name.to_owned());
            let mut expects = None;
            if let Some(spec) = s.spec {
                match spec.input(name) {
                    Some(input) => expects = Some(input.type_name),
                    None => {
                        let names: Vec<&str> = spec.inputs.iter().map(|i| i.name).collect();
                        let hint = suggestion(name, names.iter().copied()).unwrap_or_else(|| {
                            format!("kind `{}` has inputs {}", spec.name, quoted_list(&names))
                        });
                        self.c.report(
                            ProblemKind::UnknownInput,
                            key.span(),
                            format!("unknown input `{name}` in {place}"),
                            "unknown input",
                            Some(hint),
                        );
                        continue;
                    }
                }
            }
            let (from, queue) = match value.get_ref() {
                DeValue::String(text) => (Some((text.as_ref(), value.span())), None),
                DeValue::Table(inner) => {
                    let inner_place = format!("{}.{name}]", place.trim_end_matches(']'));
                    let mut from = None;
                    let mut queue = None;
                    for (k2, v2) in entries(inner) {
                        match k2.get_ref().as_ref() {
                            "from" => from = self.string("from", &inner_place, v2).map(|t| (t, v2.span())),
                            "queue" => {
                                queue = self.int_in("queue", &inner_place, v2, 1, i64::from(MAX_QUEUE));
                            }
                            _ => self.unknown_key(k2, &inner_place, INPUT_KEYS),
                        }
                    }
                    if inner.get("from").is_none() && self.complete {
                        self.c.report(
                            ProblemKind::MissingKey,
                            value.span(),
                            format!("missing `from` in {inner_place}"),
                            "needs `from = \"stage.output\"`",
                            None,
                        );
                    }
                    (from, queue.map(|q| q as u32))
                }
                _ => {
                    self.wrong_type(
                        name,
                        place,
                        value,
                        "string \"stage.output\" or table { from = .., queue = .. }",
                    );
                    (None, None)
                }
            };
            let Some((text, span)) = from else { continue };
            match text.split_once('.') {
                Some((stage, output)) if !stage.is_empty() && !output.is_empty() && !output.contains('.') => {
                    s.inputs.push(RawInput {
                        name: name.to_owned(),
                        from_stage: stage.to_owned(),
                        from_output: output.to_owned(),
                        from_span: span,
                        queue,
                        expects,
                        source: None,
                    });
                }
                _ => self.c.report(
                    ProblemKind::InvalidValue,
                    span,
                    format!("input `{name}` in {place}: `{text}` is not of the form \"stage.output\""),
                    "expected \"stage.output\"",
                    None,
                ),
            }
        }
    }

    fn custom_outputs(&mut self, table: &DeTable<'_>, place: &str) -> Option<Vec<StageOutput>> {
        let mut outputs = Vec::new();
        let mut ok = true;
        for (key, value) in entries(table) {
            let name = key.get_ref().as_ref();
            if name == kinds::STATS_OUTPUT {
                ok = false;
                self.c.report(
                    ProblemKind::Duplicate,
                    key.span(),
                    format!("output `stats` in {place} is declared, but every stage has it implicitly"),
                    "implicit output",
                    Some(format!("it publishes {}; remove this line", kinds::STAGE_STATS)),
                );
                continue;
            }
            if !valid_name(name) {
                ok = false;
                self.c.report(
                    ProblemKind::InvalidName,
                    key.span(),
                    format!("invalid output name `{name}` in {place}"),
                    "invalid name",
                    Some(format!(
                        "use 1 to {MAX_NAME_LEN} ASCII letters, digits, `_` and `-`"
                    )),
                );
                continue;
            }
            let Some(type_name) = self.string(name, place, value) else {
                ok = false;
                continue;
            };
            if !kinds::is_type_name(type_name) {
                ok = false;
                self.c.report(
                    ProblemKind::InvalidValue,
                    value.span(),
                    format!("`{type_name}` in {place} is not a payload type name"),
                    "expected owner/Name/vN",
                    Some("a type name looks like `sarex/DepthFrame/v1`".into()),
                );
                continue;
            }
            outputs.push(StageOutput {
                name: name.to_owned(),
                type_name: type_name.to_owned(),
            });
        }
        outputs.push(stats_output());
        ok.then_some(outputs)
    }

    // ----- connections between stages -----

    fn connections(&mut self, stages: &mut [RawStage]) {
        let names: Vec<String> = stages.iter().map(|s| s.name.clone()).collect();
        let outputs: HashMap<String, Option<Vec<StageOutput>>> = stages
            .iter()
            .map(|s| (s.name.clone(), s.outputs.clone()))
            .collect();
        for stage in stages.iter_mut() {
            let place = format!("[stages.{}.inputs]", stage.name);
            let mut resolved = Vec::new();
            for input in std::mem::take(&mut stage.inputs) {
                if input.from_stage == stage.name {
                    self.c.report(
                        ProblemKind::SelfConnection,
                        input.from_span.clone(),
                        format!(
                            "input `{}` of stage `{}` is connected to the stage itself (`{}.{}`)",
                            input.name, stage.name, input.from_stage, input.from_output
                        ),
                        "its own output",
                        None,
                    );
                    continue;
                }
                let Some(source_outputs) = outputs.get(&input.from_stage) else {
                    self.c.report(
                        ProblemKind::UnknownStage,
                        input.from_span.clone(),
                        format!(
                            "input `{}` in {place} names unknown stage `{}`",
                            input.name, input.from_stage
                        ),
                        "no such stage",
                        suggestion(&input.from_stage, names.iter().map(String::as_str))
                            .or_else(|| Some(format!("stages: {}", quoted_list(&names)))),
                    );
                    continue;
                };
                // A source whose kind is broken has been reported already.
                let Some(source_outputs) = source_outputs else {
                    continue;
                };
                let Some(output) = source_outputs.iter().find(|o| o.name == input.from_output) else {
                    let list: Vec<&str> = source_outputs.iter().map(|o| o.name.as_str()).collect();
                    self.c.report(
                        ProblemKind::UnknownOutput,
                        input.from_span.clone(),
                        format!(
                            "input `{}` in {place}: stage `{}` has no output `{}`",
                            input.name, input.from_stage, input.from_output
                        ),
                        "no such output",
                        suggestion(&input.from_output, list.iter().copied())
                            .or_else(|| Some(format!("its outputs: {}", quoted_list(&list)))),
                    );
                    continue;
                };
                if let Some(expected) = input.expects
                    && expected != output.type_name
                {
                    self.c.report(
                        ProblemKind::TypeMismatch,
                        input.from_span.clone(),
                        format!(
                            "input `{}` in {place} expects {expected} but `{}.{}` publishes {}",
                            input.name, input.from_stage, input.from_output, output.type_name
                        ),
                        format!("publishes {}", output.type_name),
                        None,
                    );
                    continue;
                }
                let index = names
                    .iter()
                    .position(|n| *n == input.from_stage)
                    .expect("a known stage");
                resolved.push(RawInput {
                    source: Some((index, output.type_name.clone())),
                    ..input
                });
            }
            stage.inputs = resolved;
            if let Some(spec) = stage.spec {
                for required in spec.inputs.iter().filter(|i| i.required) {
                    if stage.mentioned_inputs.contains(required.name) {
                        continue;
                    }
                    let example = stages_publishing(&outputs, required.type_name, &stage.name)
                        .map(|source| format!("e.g. `{} = \"{source}\"` in {place}", required.name))
                        .unwrap_or_else(|| format!("add `{} = \"stage.output\"` to {place}", required.name));
                    let span = stage
                        .inputs_span
                        .clone()
                        .unwrap_or_else(|| stage.table_span.clone());
                    self.c.report(
                        ProblemKind::MissingInput,
                        span,
                        format!(
                            "required input `{}` ({}) of stage `{}` is not connected",
                            required.name, required.type_name, stage.name
                        ),
                        "not connected",
                        Some(example),
                    );
                }
                // A simulated sensor on the lockstep clock renders a frame only after the
                // action for the one before: without its `action` input it would stall at
                // frame 0, silently, until the wall-time limit.
                let param = |key: &str| stage.params.get(key).and_then(toml::Value::as_str);
                if spec.name == kinds::SOURCE_KIND
                    && param("source") != Some("replay")
                    && param("clock") != Some("realtime")
                    && !stage.mentioned_inputs.contains("action")
                {
                    let span = stage
                        .inputs_span
                        .clone()
                        .unwrap_or_else(|| stage.table_span.clone());
                    let example = stages_publishing(&outputs, kinds::ACTION_COMMAND, &stage.name)
                        .map(|source| {
                            format!("e.g. `action = \"{source}\"` in {place}, or clock = \"realtime\"")
                        })
                        .unwrap_or_else(|| "connect `action`, or set clock = \"realtime\"".to_owned());
                    self.c.report(
                        ProblemKind::MissingInput,
                        span,
                        format!(
                            "the lockstep sensor `{}` needs its `action` input: it renders each frame after the action for the one before",
                            stage.name
                        ),
                        "no `action` input",
                        Some(example),
                    );
                }
            }
        }
    }

    // ----- typed access with reporting -----

    fn table<'a, 'i>(&mut self, key: &Key<'_>, value: &'a Val<'i>, place: &str) -> Option<&'a DeTable<'i>> {
        match value.get_ref() {
            DeValue::Table(table) => Some(table),
            _ => {
                self.wrong_type(key.get_ref(), place, value, "table");
                None
            }
        }
    }

    fn string<'a>(&mut self, key: &str, place: &str, value: &'a Val<'_>) -> Option<&'a str> {
        match value.get_ref() {
            DeValue::String(text) => Some(text.as_ref()),
            _ => {
                self.wrong_type(key, place, value, "string");
                None
            }
        }
    }

    fn int(&mut self, key: &str, place: &str, value: &Val<'_>) -> Option<i64> {
        match value.get_ref() {
            DeValue::Integer(i) => match i64::from_str_radix(i.as_str(), i.radix()) {
                Ok(n) => Some(n),
                Err(_) => {
                    self.out_of_range(key, place, value, &i.to_string(), "a 64-bit integer");
                    None
                }
            },
            _ => {
                self.wrong_type(key, place, value, "integer");
                None
            }
        }
    }

    fn int_in(&mut self, key: &str, place: &str, value: &Val<'_>, min: i64, max: i64) -> Option<i64> {
        let n = self.int(key, place, value)?;
        if (min..=max).contains(&n) {
            Some(n)
        } else {
            let allowed = if max == i64::MAX {
                format!("at least {min}")
            } else {
                format!("{min} to {max}")
            };
            self.out_of_range(key, place, value, &n.to_string(), &allowed);
            None
        }
    }

    /// A float; an integer is accepted.
    fn float(&mut self, key: &str, place: &str, value: &Val<'_>) -> Option<f64> {
        match value.get_ref() {
            DeValue::Float(f) => match f.as_str().parse::<f64>() {
                Ok(x) => Some(x),
                Err(_) => {
                    self.wrong_type(key, place, value, "float");
                    None
                }
            },
            DeValue::Integer(_) => self.int(key, place, value).map(|n| n as f64),
            _ => {
                self.wrong_type(key, place, value, "float");
                None
            }
        }
    }

    /// A value of a custom stage's params, converted as it is.
    fn convert(&mut self, value: &Val<'_>) -> Option<toml::Value> {
        Some(match value.get_ref() {
            DeValue::String(s) => toml::Value::String(s.to_string()),
            DeValue::Integer(_) => toml::Value::Integer(self.int("value", "params", value)?),
            DeValue::Float(f) => toml::Value::Float(f.as_str().parse().ok()?),
            DeValue::Boolean(b) => toml::Value::Boolean(*b),
            DeValue::Datetime(d) => toml::Value::Datetime(*d),
            DeValue::Array(items) => {
                let converted: Vec<Option<toml::Value>> = items.iter().map(|v| self.convert(v)).collect();
                toml::Value::Array(converted.into_iter().collect::<Option<Vec<_>>>()?)
            }
            DeValue::Table(table) => {
                let mut out = toml::Table::new();
                let mut ok = true;
                for (k, v) in entries(table) {
                    match self.convert(v) {
                        Some(v) => {
                            out.insert(k.get_ref().to_string(), v);
                        }
                        None => ok = false,
                    }
                }
                if !ok {
                    return None;
                }
                toml::Value::Table(out)
            }
        })
    }

    // ----- reports -----

    fn unknown_key(&mut self, key: &Key<'_>, place: &str, known: &[&str]) {
        let name = key.get_ref().as_ref();
        let hint = suggestion(name, known.iter().copied())
            .or_else(|| (!known.is_empty()).then(|| format!("known keys: {}", quoted_list(known))));
        self.c.report(
            ProblemKind::UnknownKey,
            key.span(),
            format!("unknown key `{name}` in {place}"),
            "unknown key",
            hint,
        );
    }

    fn wrong_type(&mut self, key: &str, place: &str, value: &Val<'_>, expected: &str) {
        let found = type_of(value.get_ref());
        self.c.report(
            ProblemKind::WrongType,
            value.span(),
            format!("wrong type for `{key}` in {place}: expected {expected}, found {found}"),
            format!("expected {expected}"),
            None,
        );
    }

    fn invalid_enum(&mut self, key: &str, place: &str, value: &Val<'_>, text: &str, allowed: &[&str]) {
        let hint = match suggestion(text, allowed.iter().copied()) {
            Some(s) => format!("{s} {}", one_of(allowed)),
            None => one_of(allowed),
        };
        self.c.report(
            ProblemKind::InvalidValue,
            value.span(),
            format!("invalid value `{text}` for `{key}` in {place}"),
            "not an allowed value",
            Some(hint),
        );
    }

    fn out_of_range(&mut self, key: &str, place: &str, value: &Val<'_>, shown: &str, allowed: &str) {
        self.c.report(
            ProblemKind::OutOfRange,
            value.span(),
            format!("`{key}` = {shown} in {place} is out of range"),
            "out of range",
            Some(format!("allowed: {allowed}")),
        );
    }
}

fn stats_output() -> StageOutput {
    StageOutput {
        name: kinds::STATS_OUTPUT.to_owned(),
        type_name: kinds::STAGE_STATS.to_owned(),
    }
}

fn quoted_list<S: AsRef<str>>(items: &[S]) -> String {
    let quoted: Vec<String> = items.iter().map(|i| format!("`{}`", i.as_ref())).collect();
    quoted.join(", ")
}

fn stages_publishing(
    outputs: &HashMap<String, Option<Vec<StageOutput>>>,
    type_name: &str,
    except: &str,
) -> Option<String> {
    let mut found: Vec<String> = outputs
        .iter()
        .filter(|(stage, _)| stage.as_str() != except)
        .filter_map(|(stage, outs)| {
            outs.as_ref()?
                .iter()
                .find(|o| o.type_name == type_name)
                .map(|o| format!("{stage}.{}", o.name))
        })
        .collect();
    found.sort();
    found.into_iter().next()
}

/// `path` with `.` and `dir/..` removed (lexically: the directory it is joined to is
/// canonical, so this only undoes the relative part's own `..`).
fn normalize(path: &Path) -> PathBuf {
    use std::path::Component;
    let mut out = PathBuf::new();
    for component in path.components() {
        match component {
            Component::CurDir => {}
            Component::ParentDir => {
                if !out.pop() {
                    out.push("..");
                }
            }
            other => out.push(other),
        }
    }
    out
}

fn finish_stage(index: usize, s: RawStage) -> Stage {
    Stage {
        index,
        name: s.name,
        kind: s.kind.unwrap_or_default(),
        spec: s.spec,
        binary: s.binary,
        params: s.params,
        inputs: s
            .inputs
            .into_iter()
            .map(|i| {
                let (stage_index, type_name) = i.source.unwrap_or((usize::MAX, String::new()));
                StageInput {
                    name: i.name,
                    stage: i.from_stage,
                    stage_index,
                    output: i.from_output,
                    type_name,
                    queue: i.queue,
                }
            })
            .collect(),
        outputs: s.outputs.unwrap_or_default(),
        restart: s.restart,
        busy_poll: s.busy_poll,
        debug_delay_ms: s.debug_delay_ms,
        host: s.host.map(|(host, _)| host),
    }
}

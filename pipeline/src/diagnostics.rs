//! Located problems in a pipeline file, rendered with miette.

use std::fmt;
use std::ops::Range;
use std::sync::Arc;

use miette::{Diagnostic, GraphicalReportHandler, GraphicalTheme, LabeledSpan, NamedSource, SourceCode};

/// What kind of problem a [`Problem`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ProblemKind {
    /// The file could not be read.
    Io,
    /// Not valid TOML (the message is the TOML parser's).
    Syntax,
    /// A key given twice, or an output declared that every stage has implicitly.
    Duplicate,
    /// A key that is not part of the format at that level.
    UnknownKey,
    /// A required key or table is missing.
    MissingKey,
    /// A value of the wrong TOML type (string, integer, float, boolean, array, table).
    WrongType,
    /// A value outside the allowed set (an enum such as `restart` or `method`), or of the
    /// wrong shape (`"stage.output"`, a payload type name).
    InvalidValue,
    /// A number outside its allowed range.
    OutOfRange,
    /// A stage name that cannot be used (it names iceoryx2 services and files).
    InvalidName,
    /// `kind` names no built-in kind and the stage is not a complete custom stage.
    UnknownKind,
    /// An input name the stage's kind does not have.
    UnknownInput,
    /// An input names a stage that does not exist.
    UnknownStage,
    /// An input names an output its source stage does not have.
    UnknownOutput,
    /// An input's source output publishes another payload type than the input expects.
    TypeMismatch,
    /// A required input is not connected.
    MissingInput,
    /// A stage's input is connected to one of its own outputs.
    SelfConnection,
    /// A path (model, weights, binary) that does not exist or cannot be used.
    BadPath,
    /// A stage placed on a host the file does not declare, or a declared host no stage runs on.
    UnknownHost,
    /// A Zenoh endpoint of a host that does not parse.
    BadEndpoint,
}

impl ProblemKind {
    /// A short code, shown by the renderer (`pipeline::unknown_key`).
    pub fn code(self) -> &'static str {
        match self {
            ProblemKind::Io => "pipeline::io",
            ProblemKind::UnknownHost => "pipeline::unknown_host",
            ProblemKind::BadEndpoint => "pipeline::bad_endpoint",
            ProblemKind::Syntax => "pipeline::syntax",
            ProblemKind::Duplicate => "pipeline::duplicate",
            ProblemKind::UnknownKey => "pipeline::unknown_key",
            ProblemKind::MissingKey => "pipeline::missing_key",
            ProblemKind::WrongType => "pipeline::wrong_type",
            ProblemKind::InvalidValue => "pipeline::invalid_value",
            ProblemKind::OutOfRange => "pipeline::out_of_range",
            ProblemKind::InvalidName => "pipeline::invalid_name",
            ProblemKind::UnknownKind => "pipeline::unknown_kind",
            ProblemKind::UnknownInput => "pipeline::unknown_input",
            ProblemKind::UnknownStage => "pipeline::unknown_stage",
            ProblemKind::UnknownOutput => "pipeline::unknown_output",
            ProblemKind::TypeMismatch => "pipeline::type_mismatch",
            ProblemKind::MissingInput => "pipeline::missing_input",
            ProblemKind::SelfConnection => "pipeline::self_connection",
            ProblemKind::BadPath => "pipeline::bad_path",
        }
    }
}

/// A 1-based line and column (the column counts characters, not bytes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Location {
    /// Line, from 1.
    pub line: usize,
    /// Column, from 1.
    pub column: usize,
}

/// One problem in a pipeline file, located at a key or value.
///
/// Its [`Display`](fmt::Display) is one line: what is wrong, where (`FILE:LINE:COLUMN`) and a
/// hint in parentheses, e.g. "unknown key `horizn` in [stages.policy.params] at
/// pipelines/default.toml:14:1 (did you mean `horizon`?)". As a [`Diagnostic`] it carries the
/// source and a label on the span, for [`Diagnostics::render`].
#[derive(Debug, Clone)]
pub struct Problem {
    kind: ProblemKind,
    message: String,
    hint: Option<String>,
    label: String,
    span: Option<Range<usize>>,
    location: Option<Location>,
    file: Arc<str>,
    source: NamedSource<Arc<str>>,
}

impl Problem {
    /// What kind of problem this is.
    pub fn kind(&self) -> ProblemKind {
        self.kind
    }

    /// What is wrong, without the location and the hint.
    pub fn message(&self) -> &str {
        &self.message
    }

    /// The hint (e.g. "did you mean `horizon`?"), if any.
    pub fn hint(&self) -> Option<&str> {
        self.hint.as_deref()
    }

    /// The byte range of the file the problem points at (None: the whole file, e.g. it could
    /// not be read).
    pub fn span(&self) -> Option<Range<usize>> {
        self.span.clone()
    }

    /// Line and column of the start of the span.
    pub fn location(&self) -> Option<Location> {
        self.location
    }

    /// The file, as it was named to [`crate::load`].
    pub fn file(&self) -> &str {
        &self.file
    }
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} at {}", self.message, self.file)?;
        if let Some(Location { line, column }) = self.location {
            write!(f, ":{line}:{column}")?;
        }
        if let Some(hint) = &self.hint {
            write!(f, " ({hint})")?;
        }
        Ok(())
    }
}

impl std::error::Error for Problem {}

impl Diagnostic for Problem {
    fn code<'a>(&'a self) -> Option<Box<dyn fmt::Display + 'a>> {
        Some(Box::new(self.kind.code()))
    }

    fn source_code(&self) -> Option<&dyn SourceCode> {
        self.span.as_ref().map(|_| &self.source as &dyn SourceCode)
    }

    fn labels(&self) -> Option<Box<dyn Iterator<Item = LabeledSpan> + '_>> {
        let span = self.span.clone()?;
        let label = LabeledSpan::new_primary_with_span(Some(self.label.clone()), span);
        Some(Box::new(std::iter::once(label)))
    }
}

/// Every problem found in one pipeline file, in file order: the error of [`crate::load`].
#[derive(Debug, Clone)]
pub struct Diagnostics {
    file: Arc<str>,
    problems: Vec<Problem>,
}

impl Diagnostics {
    /// The problems, in the order they appear in the file.
    pub fn problems(&self) -> &[Problem] {
        &self.problems
    }

    /// Number of problems (at least 1).
    pub fn len(&self) -> usize {
        self.problems.len()
    }

    /// Always false: a `Diagnostics` has at least one problem.
    pub fn is_empty(&self) -> bool {
        self.problems.is_empty()
    }

    /// The file, as it was named to [`crate::load`].
    pub fn file(&self) -> &str {
        &self.file
    }

    /// Every problem rendered with a source excerpt and a label on its span (miette's
    /// graphical handler), colours on or off, separated by blank lines; past the first
    /// [`EXCERPTS_SHOWN`], one line each (message and location), since each excerpt is found
    /// by reading the file from its start.
    pub fn render(&self, colour: bool) -> String {
        let theme = if colour {
            GraphicalTheme::unicode()
        } else {
            GraphicalTheme::unicode_nocolor()
        };
        // No wrapping: each problem's first line stays whole, for people and for grep.
        let handler = GraphicalReportHandler::new_themed(theme)
            .with_context_lines(1)
            .with_wrap_lines(false);
        let mut out = String::new();
        for problem in self.problems.iter().take(EXCERPTS_SHOWN) {
            if handler.render_report(&mut out, problem).is_err() {
                out.push_str(&problem.to_string());
                out.push('\n');
            }
            out.push('\n');
        }
        let rest = &self.problems[self.problems.len().min(EXCERPTS_SHOWN)..];
        if !rest.is_empty() {
            out.push_str(&format!(
                "{} more problem{}, without excerpts:\n",
                rest.len(),
                if rest.len() == 1 { "" } else { "s" }
            ));
            for problem in rest {
                out.push_str(&format!("  {problem}\n"));
            }
        }
        out
    }
}

impl fmt::Display for Diagnostics {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, problem) in self.problems.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{problem}")?;
        }
        Ok(())
    }
}

impl std::error::Error for Diagnostics {}

impl Diagnostic for Diagnostics {
    fn related<'a>(&'a self) -> Option<Box<dyn Iterator<Item = &'a dyn Diagnostic> + 'a>> {
        Some(Box::new(self.problems.iter().map(|p| p as &dyn Diagnostic)))
    }
}

/// Problems [`Diagnostics::render`] shows with a source excerpt; the rest get a line each.
pub const EXCERPTS_SHOWN: usize = 50;

/// Collects problems for one file, turning byte spans into locations.
pub(crate) struct Collector {
    file: Arc<str>,
    source: NamedSource<Arc<str>>,
    text: Arc<str>,
    line_starts: Vec<usize>,
    problems: Vec<Problem>,
}

impl Collector {
    pub(crate) fn new(file: &str, text: &str) -> Self {
        let text: Arc<str> = Arc::from(text);
        let mut line_starts = vec![0];
        line_starts.extend(text.match_indices('\n').map(|(i, _)| i + 1));
        Collector {
            file: Arc::from(file),
            source: NamedSource::new(file, text.clone()),
            text,
            line_starts,
            problems: Vec::new(),
        }
    }

    pub(crate) fn locate(&self, offset: usize) -> Location {
        let offset = offset.min(self.text.len());
        let line = self.line_starts.partition_point(|&start| start <= offset) - 1;
        let start = self.line_starts[line];
        let column = self
            .text
            .get(start..offset)
            .map_or(offset - start, |s| s.chars().count())
            + 1;
        Location {
            line: line + 1,
            column,
        }
    }

    /// Records a problem at `span` (clamped to the text).
    pub(crate) fn report(
        &mut self,
        kind: ProblemKind,
        span: Range<usize>,
        message: impl Into<String>,
        label: impl Into<String>,
        hint: Option<String>,
    ) {
        let end = span.end.min(self.text.len());
        let span = span.start.min(end)..end;
        let location = self.locate(span.start);
        self.problems.push(Problem {
            kind,
            message: message.into(),
            hint,
            label: label.into(),
            span: Some(span),
            location: Some(location),
            file: self.file.clone(),
            source: self.source.clone(),
        });
    }

    /// Records a problem that concerns the file as a whole (it could not be read).
    pub(crate) fn report_file(&mut self, kind: ProblemKind, message: impl Into<String>) {
        self.report_whole(kind, message, None);
    }

    /// Records a problem with no place in the text, with a hint.
    pub(crate) fn report_whole(
        &mut self,
        kind: ProblemKind,
        message: impl Into<String>,
        hint: Option<String>,
    ) {
        self.problems.push(Problem {
            kind,
            message: message.into(),
            hint,
            label: String::new(),
            span: None,
            location: None,
            file: self.file.clone(),
            source: self.source.clone(),
        });
    }

    pub(crate) fn has_problems(&self) -> bool {
        !self.problems.is_empty()
    }

    /// The problems in file order, or None if there are none.
    pub(crate) fn finish(mut self) -> Option<Diagnostics> {
        if self.problems.is_empty() {
            return None;
        }
        self.problems
            .sort_by_key(|p| p.span.as_ref().map_or((0, 0), |s| (s.start, s.end)));
        Some(Diagnostics {
            file: self.file,
            problems: self.problems,
        })
    }
}

/// The candidate closest to `word` by edit distance, if it is close enough to be a likely typo
/// (at most 1 edit for short words, about a third of the length for longer ones).
pub fn did_you_mean<'a, I>(word: &str, candidates: I) -> Option<&'a str>
where
    I: IntoIterator<Item = &'a str>,
{
    let limit = (word.chars().count() / 3).max(1);
    candidates
        .into_iter()
        .map(|c| (strsim::damerau_levenshtein(word, c), c))
        .filter(|&(d, c)| d <= limit && c != word)
        .min_by_key(|&(d, _)| d)
        .map(|(_, c)| c)
}

/// "did you mean `x`?" for the closest candidate.
pub(crate) fn suggestion<'a, I>(word: &str, candidates: I) -> Option<String>
where
    I: IntoIterator<Item = &'a str>,
{
    did_you_mean(word, candidates).map(|c| format!("did you mean `{c}`?"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locations_count_lines_and_characters_from_one() {
        let c = Collector::new("f.toml", "ab\nçd = 1\n\nx");
        assert_eq!(c.locate(0), Location { line: 1, column: 1 });
        assert_eq!(c.locate(2), Location { line: 1, column: 3 });
        assert_eq!(c.locate(3), Location { line: 2, column: 1 });
        // `ç` is two bytes, one column
        assert_eq!(c.locate(6), Location { line: 2, column: 3 });
        assert_eq!(c.locate(11), Location { line: 3, column: 1 });
        assert_eq!(c.locate(12), Location { line: 4, column: 1 });
        assert_eq!(c.locate(99), Location { line: 4, column: 2 });
    }

    #[test]
    fn did_you_mean_picks_the_closest_likely_typo() {
        let keys = ["horizon", "gamma", "method"];
        assert_eq!(did_you_mean("horizn", keys), Some("horizon"));
        assert_eq!(did_you_mean("gmama", keys), Some("gamma"));
        assert_eq!(did_you_mean("banana", keys), None);
        assert_eq!(
            did_you_mean("sensor_bridge", ["sensor-bridge", "policy"]),
            Some("sensor-bridge")
        );
    }

    #[test]
    fn a_problem_displays_message_location_and_hint() {
        let text = "[stages.policy.params]\nhorizn = 3\n";
        let mut c = Collector::new("pipelines/default.toml", text);
        c.report(
            ProblemKind::UnknownKey,
            23..29,
            "unknown key `horizn` in [stages.policy.params]",
            "unknown key",
            Some("did you mean `horizon`?".into()),
        );
        let d = c.finish().unwrap();
        assert_eq!(
            d.to_string(),
            "unknown key `horizn` in [stages.policy.params] at pipelines/default.toml:2:1 \
             (did you mean `horizon`?)"
        );
        let rendered = d.render(false);
        assert!(rendered.contains("horizn = 3"), "{rendered}");
        assert!(rendered.contains("unknown key"), "{rendered}");
        assert!(rendered.contains("pipelines/default.toml:2:1"), "{rendered}");
    }
}

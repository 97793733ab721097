//! `sarex learn semantics`.

use std::time::Instant;

use sarex_core::semantics::{LabelledScene, LearnError, SemanticModel};

use crate::cli::LearnSemanticsArgs;
use crate::files::{self, FileError};

/// Learns the semantic model from a scenes file and writes `model.json`.
pub fn semantics(args: &LearnSemanticsArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let records: Vec<(usize, LabelledScene)> = files::read_jsonl(&args.scenes)?;
    let lines: Vec<usize> = records.iter().map(|(line, _)| *line).collect();
    let scenes: Vec<LabelledScene> = records.into_iter().map(|(_, s)| s).collect();
    let located = |scene: usize, message: String| FileError::At {
        path: args.scenes.clone(),
        line: lines[scene],
        column: 1,
        message,
    };
    let (model, report) = SemanticModel::learn_with(
        &scenes,
        args.objects.as_deref(),
        args.concepts.as_deref(),
        args.fit,
    )
    .map_err(|e| match e {
        LearnError::UnknownClass { scene, ref name } => {
            located(scene, format!("class `{name}` is not in --objects"))
        }
        LearnError::UnknownConcept { scene, ref name } => {
            located(scene, format!("concept `{name}` is not in --concepts"))
        }
        LearnError::NonFinitePosition { scene, object } => {
            located(scene, format!("object {object} has a non-finite position"))
        }
        other => FileError::Content {
            path: args.scenes.clone(),
            message: other.to_string(),
        },
    })?;
    files::write_json(&args.out, &model.to_json())?;
    if report.scenes_without_concepts > 0 {
        eprintln!(
            "warning: {} of {} scenes have no concept label; the affordance model skipped them",
            report.scenes_without_concepts, report.scenes
        );
    }
    eprintln!(
        "learned {} objects x {} concepts ({} fit) from {} scenes in {:.3} s -> {}",
        model.objects.len(),
        model.concepts.len(),
        model.affordance.fit,
        report.scenes,
        started.elapsed().as_secs_f64(),
        args.out.display()
    );
    Ok(())
}

//! `sarex learn semantics` and `sarex learn explore`.

use std::time::Instant;

use sarex_core::semantics::{LabelledScene, LearnError, SemanticModel};

use crate::cli::{LearnExploreArgs, LearnSemanticsArgs};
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

/// Learns the pipeline's LfD-IRL weights from the oracle's demonstrations of the search task.
pub fn explore(args: &LearnExploreArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let expert = [("policy", "method", toml::Value::String("oracle".into()))];
    let setup = sarex_eval::episode::Setup::from_pipeline(&args.pipeline, &expert)?;
    let seeds = args.first_seed..args.first_seed + args.episodes as u64;
    let demos = sarex_eval::demos::record(&setup, seeds.clone(), args.max_steps, args.gamma)?;
    let learner = sarex_core::irl::LfdIrl {
        gamma: args.gamma,
        alpha0: args.alpha0,
        steps: args.steps,
        ..sarex_core::irl::LfdIrl::default()
    };
    let demonstrations = serde_json::json!({
        "expert": "oracle",
        "pipeline": args.pipeline.display().to_string(),
        "episodes": args.episodes,
        "first_seed": args.first_seed,
        "transitions": demos.transitions,
        "expert_successes": demos.successes,
    });
    let file = if args.method == "lfd" {
        let learned = sarex_eval::demos::learn_lfd(&demos, &learner)?;
        serde_json::json!({
            "method": "lfd",
            "names": demos.names,
            "weights": learned.weights,
            "demonstrations": demonstrations,
            "learner": learner,
        })
    } else {
        // The learner's policy runs on the households of the demonstrations.
        let learner_setup = sarex_eval::episode::Setup::from_pipeline(&args.pipeline, &[])?;
        let rollouts = sarex_eval::demos::Rollouts {
            seeds,
            max_steps: args.max_steps,
            gamma: args.gamma,
        };
        let matched = if args.method == "projection" {
            sarex_eval::demos::learn_projection(&learner_setup, &demos, &rollouts, args.iterations)?
        } else {
            sarex_eval::demos::learn_maxent(&learner_setup, &demos, &rollouts, args.iterations, args.rate)?
        };
        serde_json::json!({
            "method": args.method,
            "names": demos.names,
            "weights": matched.weights,
            "demonstrations": demonstrations,
            "learner": {
                "gamma": args.gamma,
                "iterations": args.iterations,
                "rate": (args.method == "maxent").then_some(args.rate),
                "distance_to_expert_per_iteration": matched.distances,
            },
        })
    };
    files::write_json(&args.out, &file)?;
    eprintln!(
        "learned {} {} weights from {} expert episodes ({} transitions, seeds {}..{}) in {:.1} s -> {}",
        demos.names.len(),
        args.method,
        args.episodes,
        demos.transitions,
        args.first_seed,
        args.first_seed + args.episodes as u64,
        started.elapsed().as_secs_f64(),
        args.out.display()
    );
    Ok(())
}

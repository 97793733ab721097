//! `sarex gen scenes`.

use anyhow::Context;
use sarex_core::generate::scenes::SceneSampler;
use sarex_core::generate::vocabulary::Vocabulary;

use crate::cli::GenScenesArgs;
use crate::files;

/// Samples scenes and writes them as JSON lines.
pub fn scenes(args: &GenScenesArgs) -> anyhow::Result<()> {
    let vocabulary = match args.classes {
        Some(classes) => Vocabulary::synthetic(classes, args.concepts, args.seed)
            .context("--classes must be at least 2 and --concepts at least 1")?,
        None => Vocabulary::household(),
    };
    anyhow::ensure!(args.max_concepts >= 1, "--max-concepts must be at least 1");
    let sampler = SceneSampler {
        max_concepts: args.max_concepts,
        ..SceneSampler::default()
    };
    let scenes = sampler.sample(&vocabulary, args.count, args.seed);
    files::write_jsonl(&args.out, &scenes)?;
    eprintln!(
        "wrote {} scenes ({} classes, {} concepts) to {}",
        scenes.len(),
        vocabulary.classes.len(),
        vocabulary.concepts.len(),
        args.out.display()
    );
    Ok(())
}

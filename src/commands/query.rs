//! `sarex query` and `sarex valuemap`.

use std::path::Path;

use sarex_core::semantics::{ModelFileError, NamedDetection, QueryError, SemanticModel};
use sarex_core::spatial::{GridSpec, Metric};
use serde::{Deserialize, Serialize};

use crate::cli::{MetricArg, QueryArgs, ValuemapArgs};
use crate::files::{self, FileError};

/// The detections file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct DetectionsFile {
    detections: Vec<NamedDetection>,
}

/// Reads a `model.json` file.
pub fn load_model(path: &Path) -> Result<SemanticModel, FileError> {
    let text = files::read_text(path)?;
    SemanticModel::from_json_str(&text).map_err(|e| match e {
        ModelFileError::Syntax {
            line,
            column,
            message,
        } => FileError::At {
            path: path.to_owned(),
            line,
            column,
            message: message
                .rsplit_once(" at line ")
                .map_or(message.clone(), |(m, _)| m.to_owned()),
        },
        ModelFileError::Invalid { key, message } => {
            let last = key.rsplit('.').next().unwrap_or(&key).to_owned();
            let mut error = files::key_error(path, &text, &last, &message);
            if let FileError::At { message: m, .. } | FileError::Content { message: m, .. } = &mut error {
                *m = format!("`{key}`: {message}");
            }
            error
        }
    })
}

/// Reads a detections file and resolves it against the model, with located errors.
fn load_detections(path: &Path, model: &SemanticModel) -> Result<Vec<NamedDetection>, FileError> {
    let (file, text): (DetectionsFile, String) = files::read_json(path)?;
    model.resolve(&file.detections).map_err(|e| match &e {
        QueryError::UnknownClass { index, .. } => files::nth_key_error(path, &text, "class", *index, e),
        QueryError::InvalidDetection { index, .. } => files::nth_key_error(path, &text, "class", *index, e),
        _ => FileError::Content {
            path: path.to_owned(),
            message: e.to_string(),
        },
    })?;
    Ok(file.detections)
}

/// Prints the query answer as one JSON document.
pub fn query(args: &QueryArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.tau.is_finite(), "--tau must be a finite number");
    let model = load_model(&args.model)?;
    let detections = load_detections(&args.detections, &model)?;
    let answer = model.query(&detections, args.tau)?;
    println!("{}", serde_json::to_string(&answer)?);
    Ok(())
}

/// The value-map file.
#[derive(Debug, Serialize)]
struct ValueMapFile<'a> {
    width: usize,
    height: usize,
    values: &'a [f64],
}

/// Writes the value map of one target over the grid.
pub fn valuemap(args: &ValuemapArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.width > 0 && args.height > 0,
        "--width and --height must be at least 1"
    );
    anyhow::ensure!(
        args.resolution > 0.0 && args.resolution.is_finite(),
        "--resolution must be a positive number of metres"
    );
    anyhow::ensure!(
        args.sigma_min > 0.0 && args.sigma_min.is_finite(),
        "--sigma-min must be positive"
    );
    anyhow::ensure!(args.z.is_finite(), "--z must be a finite number");
    let model = load_model(&args.model)?;
    let detections = load_detections(&args.detections, &model)?;
    if model.class_id(&args.target).is_none() {
        anyhow::bail!(
            "--target `{}` is not a class of {} (classes: {})",
            args.target,
            args.model.display(),
            model.objects.join(", ")
        );
    }
    let grid = GridSpec {
        width: args.width,
        height: args.height,
        resolution: args.resolution,
        origin: args.origin,
        z: args.z,
    };
    let metric = match args.metric {
        MetricArg::Planar => Metric::Planar,
        MetricArg::ThreeD => Metric::ThreeD,
    };
    let values = model.value_grid(&args.target, &detections, &grid, metric, args.sigma_min)?;
    files::write_json(
        &args.out,
        &ValueMapFile {
            width: args.width,
            height: args.height,
            values: &values,
        },
    )?;
    Ok(())
}

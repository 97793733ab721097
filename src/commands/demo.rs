//! `sarex demo`: the offline method end to end on generated data.

use std::time::Instant;

use sarex_core::costmap::{self, Basis};
use sarex_core::generate::demos::{self, DemoSpec, IrlProblem, ProblemSpec};
use sarex_core::generate::scenes::SceneSampler;
use sarex_core::generate::vocabulary::Vocabulary;
use sarex_core::generate::world::{World, WorldSpec};
use sarex_core::irl;
use sarex_core::mdp::{GridMdp, ValueIteration};
use sarex_core::semantics::{DEFAULT_SIGMA_MIN, DEFAULT_TAU, NamedDetection, SemanticModel};
use sarex_core::spatial::{self, GridSpec, Metric};

use crate::cli::DemoArgs;
use crate::files;

/// Runs the demo and prints what each step found.
pub fn run(args: &DemoArgs) -> anyhow::Result<()> {
    let vocabulary = Vocabulary::household();
    let names = vocabulary.class_names();

    println!("1. Learning the semantic model from 5,000 generated household scenes");
    let started = Instant::now();
    let scenes = SceneSampler::default().sample(&vocabulary, 5000, args.seed);
    let (model, _) = SemanticModel::learn(&scenes, Some(&names), Some(&vocabulary.concept_names()))?;
    println!(
        "   {} classes, {} concepts, learned in {:.0} ms",
        model.objects.len(),
        model.concepts.len(),
        started.elapsed().as_secs_f64() * 1e3
    );

    let world = World::generate(&vocabulary, &WorldSpec::default(), args.seed)?;
    let room = &world.furniture[0];
    let seen_concept = &vocabulary.concepts[room.concept];
    println!(
        "\n2. A {} x {} house ({} m cells) with {} rooms; the robot stands by the {} and sees:",
        world.width,
        world.height,
        world.resolution_m,
        world.furniture.len(),
        names[room.class]
    );
    // The robot sees the anchor of the first room and the first two of its objects.
    let members: Vec<_> = world
        .objects
        .iter()
        .filter(|o| o.class == room.class || seen_concept.members.iter().any(|m| m.class == o.class))
        .collect();
    let detections: Vec<NamedDetection> = members
        .iter()
        .take(3)
        .map(|o| NamedDetection {
            class: names[o.class].clone(),
            position: o.position,
            confidence: 0.9,
        })
        .collect();
    for d in &detections {
        println!(
            "   {:<14} at ({:.2}, {:.2}, {:.2}) m",
            d.class, d.position[0], d.position[1], d.position[2]
        );
    }
    let answer = model.query(&detections, DEFAULT_TAU)?;
    let mut concepts = answer.concepts.clone();
    concepts.sort_by(|a, b| b.p.total_cmp(&a.p));
    println!(
        "\n3. Concepts (y = Mx): {}",
        concepts
            .iter()
            .take(3)
            .map(|c| format!("{} {:.2}", c.name, c.p))
            .collect::<Vec<_>>()
            .join(", ")
    );
    println!("   truth: the robot is in the {} room", seen_concept.name);
    println!(
        "   search order (by neediness z): {}",
        answer
            .search_order
            .iter()
            .take(5)
            .cloned()
            .collect::<Vec<_>>()
            .join(", ")
    );

    let target = answer
        .search_order
        .first()
        .cloned()
        .unwrap_or_else(|| names[0].clone());
    let grid = GridSpec {
        width: world.width,
        height: world.height,
        resolution: world.resolution_m,
        origin: [0.0, 0.0],
        z: 0.0,
    };
    let values = model.value_grid(&target, &detections, &grid, Metric::Planar, DEFAULT_SIGMA_MIN)?;
    let best = spatial::argmax(&values).unwrap_or(0);
    let estimate = world.cell_centre(best);
    println!(
        "\n4. Value map of `{target}`: best estimate ({:.2}, {:.2}) m",
        estimate[0], estimate[1]
    );
    let target_id = model.class_id(&target).unwrap_or(0);
    if let Some(truth) = world
        .objects
        .iter()
        .filter(|o| o.class == target_id)
        .map(|o| o.position)
        .min_by(|a, b| {
            let d = |p: &[f64; 3]| (p[0] - estimate[0]).hypot(p[1] - estimate[1]);
            d(a).total_cmp(&d(b))
        })
    {
        println!(
            "   nearest true `{target}` at ({:.2}, {:.2}) m: {:.2} m away",
            truth[0],
            truth[1],
            (truth[0] - estimate[0]).hypot(truth[1] - estimate[1])
        );
    }

    let distance =
        costmap::distance_transform(world.width, world.height, &world.occupied, world.resolution_m)?;
    let basis = Basis::build(
        world.width,
        world.height,
        vec![(format!("value_{target}"), values)],
        &distance,
        &costmap::DEFAULT_RADII_M,
        &world.free(),
        costmap::DEFAULT_R_MIN,
    )?;
    let mdp = GridMdp::new(world.width, world.height, world.occupied.clone(), 0.95, 0.1)?;
    let mut weights = vec![0.1; basis.len()];
    weights[0] = 0.7;
    let started = Instant::now();
    let solution = ValueIteration::default().solve(&mdp, &basis.reward(&weights)?, None)?;
    println!(
        "\n5. Grid MDP over {} free cells, R = w·phi: value iteration converged in {} sweeps, {:.2} ms",
        (0..mdp.num_cells()).filter(|&s| !mdp.is_blocked(s)).count(),
        solution.iterations,
        started.elapsed().as_secs_f64() * 1e3
    );

    println!("\n6. Learning the reward from 16 noisy expert demonstrations (true weights known):");
    let problem = IrlProblem::generate(&ProblemSpec::default(), args.seed)?;
    let solver = ValueIteration::default();
    let expert = problem.expert_policy(&solver)?;
    let demonstrations = demos::demonstrate(&problem.mdp, &expert, &DemoSpec::default(), args.seed);
    println!(
        "   {:<11} {:>9} {:>10} {:>8} {:>10} {:>7}",
        "method", "EVD", "agreement", "cosine", "ms", "solves"
    );
    for method in sarex_core::irl::Learner::ALL {
        let (learned, seconds) = method.learn_timed(
            &sarex_core::irl::LearnerSettings::default(),
            &problem.mdp,
            &problem.basis,
            &demonstrations,
        )?;
        let score = irl::evaluate(
            &problem.mdp,
            &problem.basis,
            &problem.true_weights,
            &learned.weights,
            &solver,
        )?;
        println!(
            "   {method:<11} {:>9.4} {:>10.3} {:>8.3} {:>10.2} {:>7}",
            score.evd,
            score.agreement,
            score.cosine,
            seconds * 1e3,
            learned.mdp_solves
        );
    }

    if let Some(dir) = &args.keep {
        std::fs::create_dir_all(dir)?;
        files::write_json(&dir.join("model.json"), &model.to_json())?;
        files::write_jsonl(&dir.join("scenes.jsonl"), &scenes)?;
        files::write_json(
            &dir.join("detections.json"),
            &serde_json::json!({ "detections": detections }),
        )?;
        println!(
            "\nwrote model.json, scenes.jsonl and detections.json to {}",
            dir.display()
        );
    }
    Ok(())
}

//! Command-line arguments.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};
use sarex_record::write::Compression;

/// SAREx: semantic, affordance-based robot exploration.
#[derive(Debug, Parser)]
#[command(name = "sarex", version, about, propagate_version = true)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Generate data with ground truth: labelled scenes or expert demonstrations.
    #[command(subcommand)]
    Gen(Gen),
    /// Learn a semantic model from scenes, or reward weights from demonstrations.
    #[command(subcommand)]
    Learn(Learn),
    /// Concept probabilities, correlated objects, neediness and search order for detections.
    Query(QueryArgs),
    /// The value map of one target class over a grid of cell centres.
    Valuemap(ValuemapArgs),
    /// Solve a grid MDP by value iteration.
    Solve(SolveArgs),
    /// Evaluations.
    #[command(subcommand)]
    Eval(Eval),
    /// Benchmarks whose figures go into BENCHMARKS.md.
    Bench(BenchArgs),
    /// The offline demo: scenes, semantic model, a query in a generated house, a value map,
    /// a solved MDP and the three reward learners, in a temporary directory.
    Demo(DemoArgs),
    /// Validate a pipeline file without starting anything; reports every problem, located.
    Check(CheckArgs),
    /// Run a pipeline: every stage as a supervised child process, until the episode ends.
    Run(RunArgs),
    /// Record a running pipeline's topics into an MCAP file, until Ctrl-C or the run's end.
    Record(RecordArgs),
    /// Play a recording into a pipeline in place of its source stage.
    Play(PlayArgs),
    /// Describe an MCAP recording: channels, counts, rates, compression, attachments, damage.
    Info(InfoArgs),
    /// Latency profile (per stage, per hop, end to end) of a running pipeline or a recording.
    Profile(ProfileArgs),
    /// Export a recording: viewable in Foxglove (its channels plus derived JSON ones), or as
    /// JSON lines.
    Export(ExportArgs),
    /// Run one built-in stage (what `sarex run` starts, one process per stage).
    #[command(hide = true)]
    Stage(StageCommand),
    /// The echoing side of `sarex bench hop` (started by it as a child process).
    #[command(hide = true)]
    BenchPeer(BenchPeerArgs),
}

/// `sarex gen ...`
#[derive(Debug, Subcommand)]
pub enum Gen {
    /// Labelled scenes (JSON lines) sampled from a vocabulary with ground truth.
    Scenes(GenScenesArgs),
    /// A ground-truth IRL problem (basis file) and expert demonstrations (JSON lines).
    Demos(GenDemosArgs),
}

/// `sarex gen scenes`
#[derive(Debug, Args)]
pub struct GenScenesArgs {
    /// Number of scenes.
    #[arg(long)]
    pub count: usize,
    /// Random seed: the same seed gives the same scenes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output file (JSON lines).
    #[arg(long)]
    pub out: PathBuf,
    /// Use a synthetic vocabulary of this many classes instead of the household one.
    #[arg(long)]
    pub classes: Option<usize>,
    /// Concepts of the synthetic vocabulary (with --classes).
    #[arg(long, default_value_t = 8, requires = "classes")]
    pub concepts: usize,
    /// Most concepts going on in one scene.
    #[arg(long, default_value_t = 3)]
    pub max_concepts: usize,
}

/// `sarex gen demos`
#[derive(Debug, Args)]
pub struct GenDemosArgs {
    /// Random seed for the world, the true weights and the demonstrations.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Number of demonstrations.
    #[arg(long, default_value_t = 16)]
    pub count: usize,
    /// Transitions per demonstration.
    #[arg(long, default_value_t = 40)]
    pub length: usize,
    /// Probability that the expert takes a random action (epsilon noise).
    #[arg(long, default_value_t = 0.1)]
    pub noise: f64,
    /// Map width in cells.
    #[arg(long, default_value_t = 32)]
    pub width: usize,
    /// Map height in cells.
    #[arg(long, default_value_t = 32)]
    pub height: usize,
    /// Cell side (m).
    #[arg(long, default_value_t = 0.25)]
    pub resolution: f64,
    /// Number of search targets (value-map basis functions).
    #[arg(long, default_value_t = 3)]
    pub targets: usize,
    /// Discount factor.
    #[arg(long, default_value_t = 0.95)]
    pub gamma: f64,
    /// Slip probability of the motion model.
    #[arg(long, default_value_t = 0.1)]
    pub slip: f64,
    /// Output: the demonstrations (JSON lines).
    #[arg(long)]
    pub out: PathBuf,
    /// Output: the basis and MDP the demonstrations live in.
    #[arg(long)]
    pub basis_out: PathBuf,
    /// Output: the ground truth (true weights), for evaluating a learner.
    #[arg(long)]
    pub truth_out: Option<PathBuf>,
}

/// `sarex learn ...`
#[derive(Debug, Subcommand)]
pub enum Learn {
    /// Learn the spatial and affordance models from labelled scenes.
    Semantics(LearnSemanticsArgs),
    /// Learn reward weights from demonstrations.
    Reward(LearnRewardArgs),
    /// Learn the pipeline's reward weights from demonstrations of the search task: an
    /// expert that knows where the targets are (the oracle policy) in generated households,
    /// over the basis the value map stage builds (LfD-IRL).
    Explore(LearnExploreArgs),
}

/// `sarex learn explore`
#[derive(Debug, Args)]
pub struct LearnExploreArgs {
    /// The pipeline whose stages' parameters (basis, sensor, world) the demonstrations use.
    #[arg(long, default_value = "pipelines/default.toml")]
    pub pipeline: PathBuf,
    /// Demonstration episodes (households).
    #[arg(long, default_value_t = 32)]
    pub episodes: usize,
    /// Seed of the first household; keep the range apart from the seeds you evaluate on.
    #[arg(long, default_value_t = 10_000)]
    pub first_seed: u64,
    /// Step budget per demonstration.
    #[arg(long, default_value_t = 300)]
    pub max_steps: u64,
    /// Discount γ of the feature gains.
    #[arg(long, default_value_t = 0.95)]
    pub gamma: f64,
    /// LfD-IRL initial step size.
    #[arg(long, default_value_t = 0.05)]
    pub alpha0: f64,
    /// LfD-IRL gradient steps per demonstration.
    #[arg(long, default_value_t = 5)]
    pub steps: usize,
    /// The learner: `lfd` (the seed's LfD-IRL on the demonstrations' feature gains),
    /// `projection` (Abbeel & Ng 2004) or `maxent` (Ziebart et al. 2008), both matching
    /// feature expectations by running the policy on the demonstrations' households.
    #[arg(long, default_value = "lfd", value_parser = ["lfd", "projection", "maxent"])]
    pub method: String,
    /// Candidates the projection method and max-ent IRL try (each runs the policy once per
    /// demonstration household).
    #[arg(long, default_value_t = 8)]
    pub iterations: usize,
    /// Max-ent IRL step size (divided by √(i + 1) at iteration i).
    #[arg(long, default_value_t = 0.5)]
    pub rate: f64,
    /// Output weights file.
    #[arg(long)]
    pub out: PathBuf,
}

/// `sarex learn semantics`
#[derive(Debug, Args)]
pub struct LearnSemanticsArgs {
    /// Labelled scenes (JSON lines).
    #[arg(long)]
    pub scenes: PathBuf,
    /// Output model file.
    #[arg(long)]
    pub out: PathBuf,
    /// The object vocabulary and its order, comma-separated (default: order of first
    /// appearance).
    #[arg(long, value_delimiter = ',')]
    pub objects: Option<Vec<String>>,
    /// The concept vocabulary and its order, comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub concepts: Option<Vec<String>>,
    /// How the object–affordance matrix M is fitted: `least-squares` (minimum-norm least
    /// squares, eq. 3.11–3.14; rows need not sum to 1) or `simplex` (least squares with every
    /// row of M non-negative and summing to 1, eq. 3.7).
    #[arg(
        long,
        default_value = "least-squares",
        value_parser = clap::builder::TypedValueParser::map(
            clap::builder::PossibleValuesParser::new(["least-squares", "simplex"]),
            |name: String| match name.as_str() {
                "simplex" => sarex_core::affordance::Fit::Simplex,
                _ => sarex_core::affordance::Fit::LeastSquares,
            },
        ),
    )]
    pub fit: sarex_core::affordance::Fit,
}

/// The reward learners.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Method {
    /// LfD-IRL, the seed's algorithm 1.
    Lfd,
    /// Abbeel & Ng 2004, projection method.
    Projection,
    /// Ziebart et al. 2008, maximum-entropy IRL.
    Maxent,
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

impl Method {
    /// The learner of the library.
    pub fn learner(self) -> sarex_core::irl::Learner {
        use sarex_core::irl::Learner;
        match self {
            Method::Lfd => Learner::Lfd,
            Method::Projection => Learner::Projection,
            Method::Maxent => Learner::Maxent,
        }
    }

    /// The name used on the command line and in weights files.
    pub fn name(self) -> &'static str {
        self.learner().name()
    }
}

/// `sarex learn reward`
#[derive(Debug, Args)]
pub struct LearnRewardArgs {
    /// The learner.
    #[arg(long, value_enum)]
    pub method: Method,
    /// Demonstrations (JSON lines).
    #[arg(long)]
    pub demos: PathBuf,
    /// The basis file.
    #[arg(long)]
    pub basis: PathBuf,
    /// Output weights file.
    #[arg(long)]
    pub out: PathBuf,
    /// LfD-IRL: initial step size.
    #[arg(long, default_value_t = 0.05)]
    pub alpha0: f64,
    /// LfD-IRL: gradient steps per demonstration.
    #[arg(long, default_value_t = 5)]
    pub steps: usize,
    /// Projection and max-ent: most iterations (one MDP solve each).
    #[arg(long, default_value_t = 30)]
    pub iterations: usize,
}

/// `sarex query`
#[derive(Debug, Args)]
pub struct QueryArgs {
    /// The model file.
    #[arg(long)]
    pub model: PathBuf,
    /// The detections file.
    #[arg(long)]
    pub detections: PathBuf,
    /// Classes detected with at least this confidence are left out of the search order.
    #[arg(long, default_value_t = sarex_core::semantics::DEFAULT_TAU)]
    pub tau: f64,
}

/// Distance metric of a value map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MetricArg {
    /// x and y only (a ground robot's grid map).
    Planar,
    /// Full 3-D distance.
    #[value(name = "3d")]
    ThreeD,
}

/// `sarex valuemap`
#[derive(Debug, Args)]
pub struct ValuemapArgs {
    /// The model file.
    #[arg(long)]
    pub model: PathBuf,
    /// The detections file.
    #[arg(long)]
    pub detections: PathBuf,
    /// Target class.
    #[arg(long)]
    pub target: String,
    /// Grid width in cells (1 to 4096).
    #[arg(long, value_parser = grid_side)]
    pub width: usize,
    /// Grid height in cells (1 to 4096).
    #[arg(long, value_parser = grid_side)]
    pub height: usize,
    /// Cell side (m).
    #[arg(long)]
    pub resolution: f64,
    /// Map-frame position (m) of the grid's corner, as X,Y.
    #[arg(long, value_parser = parse_origin, allow_hyphen_values = true)]
    pub origin: [f64; 2],
    /// Distance metric.
    #[arg(long, value_enum, default_value_t = MetricArg::Planar)]
    pub metric: MetricArg,
    /// Height (m) of the cell centres for the 3d metric.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub z: f64,
    /// Floor (m) on the standard deviation of every relation.
    #[arg(long, default_value_t = sarex_core::semantics::DEFAULT_SIGMA_MIN)]
    pub sigma_min: f64,
    /// Output file.
    #[arg(long)]
    pub out: PathBuf,
}

/// The largest grid side `sarex valuemap` computes: 4096² cells of 8 bytes is 128 MiB.
const MAX_GRID_SIDE: usize = 4096;

/// The most worker threads `sarex solve` starts.
const MAX_THREADS: usize = 256;

fn bounded(text: &str, what: &str, max: usize) -> Result<usize, String> {
    let n: usize = text
        .trim()
        .parse()
        .map_err(|_| format!("`{text}` is not a whole number"))?;
    if (1..=max).contains(&n) {
        Ok(n)
    } else {
        Err(format!("{what} must be 1 to {max}, got {n}"))
    }
}

fn grid_side(text: &str) -> Result<usize, String> {
    bounded(text, "a grid side", MAX_GRID_SIDE)
}

fn thread_count(text: &str) -> Result<usize, String> {
    bounded(text, "the thread count", MAX_THREADS)
}

fn parse_origin(text: &str) -> Result<[f64; 2], String> {
    let parts: Vec<&str> = text.split(',').collect();
    let [x, y] = parts.as_slice() else {
        return Err(format!("expected X,Y, got `{text}`"));
    };
    let parse = |v: &str| {
        v.trim()
            .parse::<f64>()
            .ok()
            .filter(|f| f.is_finite())
            .ok_or_else(|| format!("`{v}` is not a finite number"))
    };
    Ok([parse(x)?, parse(y)?])
}

/// `sarex solve`
#[derive(Debug, Args)]
pub struct SolveArgs {
    /// The MDP file.
    #[arg(long)]
    pub mdp: PathBuf,
    /// Output solution file.
    #[arg(long)]
    pub out: PathBuf,
    /// Worker threads, 1 to 256 (default: all cores; 1 for single-threaded).
    #[arg(long, value_parser = thread_count)]
    pub threads: Option<usize>,
    /// Most sweeps before giving up.
    #[arg(long, default_value_t = 100_000)]
    pub max_iterations: usize,
}

/// `sarex eval ...`
#[derive(Debug, Subcommand)]
pub enum Eval {
    /// The three reward learners on generated maps and demonstrations, for 1..32 demonstrations.
    Irl(EvalIrlArgs),
    /// Object search: seeded episodes per policy through the stage libraries in one process;
    /// success rate and SPL with 95 % intervals (method.md §6).
    Explore(EvalExploreArgs),
    /// The affordance fits (least squares, simplex) on held-out generated scenes: concept
    /// accuracy and the plausibility of the semantic stage's targets from partial views.
    Semantics(EvalSemanticsArgs),
    /// One object-search episode, drawn: the map, what the camera looked at, the first open
    /// target's belief, the objects and the robot's path (SVG or PNG by extension).
    Episode(EvalEpisodeArgs),
}

/// `sarex eval explore`
#[derive(Debug, Args)]
pub struct EvalExploreArgs {
    /// The pipeline whose stages' parameters the episodes use.
    #[arg(long, default_value = "pipelines/default.toml")]
    pub pipeline: PathBuf,
    /// Episodes per policy.
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Seed of the first episode (episode e has seed S + e).
    #[arg(long, default_value_t = 1)]
    pub first_seed: u64,
    /// Policies, comma-separated: lfd, lfd-static, projection, projection-static, maxent,
    /// maxent-static, greedy, frontier, random, oracle.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "lfd,lfd-static,projection,projection-static,maxent,maxent-static,greedy,frontier,random,oracle"
    )]
    pub policies: Vec<String>,
    /// Step budget per episode.
    #[arg(long, default_value_t = 300)]
    pub max_steps: u64,
    /// Write the table as CSV here.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Write every episode (targets, outcomes, path lengths, actions) as JSON lines here.
    #[arg(long)]
    pub episodes_out: Option<PathBuf>,
    /// Draw success and SPL per policy with their 95 % intervals (SVG or PNG by extension).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Print the table as JSON instead.
    #[arg(long)]
    pub json: bool,
}

/// `sarex eval episode`
#[derive(Debug, Args)]
pub struct EvalEpisodeArgs {
    /// The episode's seed (world, start pose, noise), as `sarex eval explore` numbers them.
    #[arg(long)]
    pub seed: u64,
    /// Policy: lfd, lfd-static, projection, projection-static, maxent, maxent-static, greedy, frontier, random, oracle.
    #[arg(long, default_value = "lfd")]
    pub policy: String,
    /// The pipeline whose stages' parameters the episode uses.
    #[arg(long, default_value = "pipelines/default.toml")]
    pub pipeline: PathBuf,
    /// Step budget.
    #[arg(long, default_value_t = 300)]
    pub max_steps: u64,
    /// Draw the episode here (SVG or PNG by extension).
    #[arg(long)]
    pub plot: PathBuf,
}

/// `sarex eval semantics`
#[derive(Debug, Args)]
pub struct EvalSemanticsArgs {
    /// Training scenes.
    #[arg(long, default_value_t = 5000)]
    pub train: usize,
    /// Seed of the training scenes (1: the bundled model's).
    #[arg(long, default_value_t = 1)]
    pub train_seed: u64,
    /// Test scenes.
    #[arg(long, default_value_t = 2000)]
    pub test: usize,
    /// Seed of the test scenes and their partial views (not the training seed).
    #[arg(long, default_value_t = 77)]
    pub test_seed: u64,
    /// Probability that each object of a test scene is observed, in (0, 1].
    #[arg(long, default_value_t = 0.5)]
    pub seen: f64,
    /// Search targets per scene, chosen as the semantic stage chooses them.
    #[arg(long, default_value_t = 2)]
    pub targets: usize,
    /// Confidence from which a class counts as found, in (0, 0.85].
    #[arg(long, default_value_t = 0.5)]
    pub tau: f64,
    /// Print the table as JSON instead.
    #[arg(long)]
    pub json: bool,
}

/// `sarex eval irl`
#[derive(Debug, Args)]
pub struct EvalIrlArgs {
    /// Random seed of the first problem.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Problems (worlds and true weights) averaged over.
    #[arg(long, default_value_t = 3)]
    pub problems: usize,
    /// Demonstration counts to evaluate, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8,16,32")]
    pub demos: Vec<usize>,
    /// Transitions per demonstration.
    #[arg(long, default_value_t = 40)]
    pub length: usize,
    /// Expert noise (probability of a random action).
    #[arg(long, default_value_t = 0.1)]
    pub noise: f64,
    /// Map side in cells.
    #[arg(long, default_value_t = 32)]
    pub size: usize,
    /// CSV output.
    #[arg(long, default_value = "irl-eval.csv")]
    pub csv: PathBuf,
}

/// What to benchmark.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BenchTarget {
    /// Value-iteration backups per second, 64² to 1024² states, one and two threads.
    Vi,
    /// `learn semantics` on 10,000 scenes of 50 classes.
    Semantics,
    /// LfD-IRL learning time against the projection method and max-ent.
    Irl,
    /// End-to-end pipeline latency (sensor frame to action) at 30 Hz, 320x240 frames, a
    /// 128x128 map, with the per-stage split.
    Pipeline,
    /// One hop between two processes (bare iceoryx2, a sarex stage hop, a Unix socket with
    /// bincode), 64 B to 4 MiB, busy-polling and event-driven; and the header stamping cost.
    Hop,
    /// All of the above.
    All,
    /// Recorder throughput (308 B, 10 kB, 1 MiB samples, zstd on and off) and the
    /// recorder's effect on end-to-end pipeline latency (not part of `all`).
    Record,
    /// The realtime pipeline at 30 Hz for `--minutes`, every stage's memory, descriptors,
    /// shared memory, losses and end-to-end latency sampled every `--every` seconds; a table,
    /// a verdict and a plot (not part of `all`).
    Soak,
    /// Value iteration per decision, as the policy stage solves: one episode's rewards
    /// (`pipelines/realtime.toml`, the map sides of `--map`, default 128) solved by each sweep
    /// order and stopping test, sweeps and solve time against Jacobi with the sup-norm test
    /// (not part of `all`).
    Decide,
}

/// `sarex bench`
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// What to measure.
    #[arg(value_enum, default_value_t = BenchTarget::All)]
    pub target: BenchTarget,
    /// Repetitions per measurement (the median is reported).
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    /// `hop`: a few round trips per row only; `pipeline`: 20-step runs and two search trials;
    /// `record`: 1/200 of the samples and one 30-step run (all check the machinery; the
    /// figures mean nothing).
    #[arg(long)]
    pub quick: bool,
    /// `hop`, `pipeline`: also print the results as one JSON object on one line.
    #[arg(long)]
    pub json: bool,
    /// `hop`: only these payload sizes in bytes (of 64, 4096, 65536, 1048576, 4194304).
    #[arg(long, value_delimiter = ',')]
    pub sizes: Vec<usize>,
    /// `hop`: runs of the whole two-process suite (the verdict asks the targets of each).
    #[arg(long, default_value_t = 3)]
    pub runs: usize,
    /// `hop`: only these modes.
    #[arg(long, value_enum, value_delimiter = ',')]
    pub modes: Vec<HopMode>,
    /// `hop`: instead, one hop bridged between two hosts over the Zenoh link against the local
    /// iceoryx2 hop (`pipelines/two-hosts.toml` on loopback); `pipeline`: also the 30 Hz run
    /// split over two hosts (`pipelines/realtime-two-hosts.toml`) against one host.
    #[arg(long)]
    pub zenoh: bool,
    /// `pipeline`: instead, the 30 Hz run with a live Foxglove viewer subscribed to every
    /// channel (`--foxglove`'s view) against the run without one, alternating.
    #[arg(long, conflicts_with = "zenoh")]
    pub foxglove: bool,
    /// `pipeline`: the 30 Hz run once per map side in cells (e.g. 128,256,512) instead of the
    /// rate search: end-to-end p50/p99/max per size; `decide`: the map sides to solve on.
    #[arg(long, value_delimiter = ',')]
    pub map: Vec<u32>,
    /// `pipeline`: a stage parameter over `pipelines/realtime.toml`'s for every run of the
    /// bench, `stage.key=value` as `sarex run --set` takes it (repeatable; e.g.
    /// `policy.budget_ms=4`).
    #[arg(long = "set", value_name = "STAGE.KEY=VALUE")]
    pub set: Vec<String>,
    /// `record`: only these parts (default: both).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub parts: Vec<RecordPart>,
    /// `record`: only these payloads (default: all four).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub payloads: Vec<RecordPayload>,
    /// `record`: the compressions to measure (default: none, zstd, zstd:-3, lz4).
    #[arg(long = "compressions", value_delimiter = ',', value_name = "LIST")]
    pub compressions: Vec<Compression>,
    /// `record`: where the recordings go (default: the system's temporary directory); a
    /// directory on /dev/shm takes the disk out of the measurement.
    #[arg(long)]
    pub dir: Option<PathBuf>,
    /// `soak`: how long the pipeline runs, minutes.
    #[arg(long, default_value_t = 30.0)]
    pub minutes: f64,
    /// `soak`: seconds between samples.
    #[arg(long, default_value_t = 60.0)]
    pub every: f64,
    /// `soak`: the plot's file (.png or .svg).
    #[arg(long, default_value = "soak.png")]
    pub plot: PathBuf,
    /// `soak`: no run; the table, verdict and plot of an earlier soak's `--json` output.
    #[arg(long, value_name = "FILE")]
    pub from: Option<PathBuf>,
    /// `decide`: the episode's steps, a decision each (`--quick`: 12).
    #[arg(long, default_value_t = 300, value_parser = clap::value_parser!(u64).range(1..))]
    pub steps: u64,
}

/// A part of `sarex bench record`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RecordPart {
    /// The recorder's loss-free rate per payload size, against the MCAP writer alone and
    /// plain file writes of the same bytes.
    Throughput,
    /// The realtime and default pipelines' end-to-end latency with and without `--record`.
    Latency,
}

/// A payload of `sarex bench record`'s throughput part.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RecordPayload {
    /// `ActionCommand`, 308 B recorded.
    Action,
    /// A 100 × 100 `OccupancyMap`, 10 kB recorded.
    Map,
    /// A 458 × 458 `ValueGrid` of smooth values, 1 MiB recorded.
    GridSmooth,
    /// A 458 × 458 `ValueGrid` of random values, 1 MiB recorded.
    GridRandom,
}

/// How a `sarex bench hop` measurement moves its samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum HopTransport {
    /// A plain iceoryx2 publisher and subscriber, no user header.
    Bare,
    /// sarex-stage-runtime's `Output` and `Input` inside `Runtime::run`.
    Sarex,
    /// A Unix domain socket, length-prefixed bincode frames.
    Uds,
    /// The Zenoh link between two hosts' runs (`--zenoh`).
    Zenoh,
}

/// How a `sarex bench hop` receiver waits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum HopMode {
    /// Spin on the receive call.
    Busy,
    /// Sleep until woken (an iceoryx2 event service, or a blocking read).
    Event,
}

/// `sarex bench-peer` (hidden): echoes every sample of one `sarex bench hop` measurement.
#[derive(Debug, Args)]
pub struct BenchPeerArgs {
    /// The transport under test.
    #[arg(long, value_enum)]
    pub transport: HopTransport,
    /// How to wait for the next sample.
    #[arg(long, value_enum)]
    pub mode: HopMode,
    /// Payload size in bytes.
    #[arg(long)]
    pub size: usize,
    /// The measurement's iceoryx2 prefix.
    #[arg(long, default_value = "")]
    pub prefix: String,
    /// The socket to connect to (`uds`), or the run directory (`sarex`: pid and summary files).
    #[arg(long)]
    pub path: PathBuf,
    /// `zenoh`: the publishing host's iceoryx2 prefix (the local hop is taken from there).
    #[arg(long)]
    pub local_prefix: Option<String>,
    /// `zenoh`: the TCP ports of the two hosts (robot, workstation).
    #[arg(long, value_delimiter = ',')]
    pub ports: Vec<u16>,
    /// `zenoh`: the first frame timed (those before are the warm-up).
    #[arg(long, default_value_t = 0)]
    pub timed_from: u64,
}

/// `sarex demo`
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Keep the generated files in this directory instead of a temporary one.
    #[arg(long)]
    pub keep: Option<PathBuf>,
}

/// `sarex check`
#[derive(Debug, Args)]
pub struct CheckArgs {
    /// The pipeline file.
    pub file: PathBuf,
}

/// `sarex run`
#[derive(Debug, Args)]
pub struct RunArgs {
    /// The pipeline file.
    #[arg(default_value = "pipelines/default.toml")]
    pub file: PathBuf,
    /// Seed passed to every stage (default: the file's `seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Limits, status display, run directory and parameter overrides.
    #[command(flatten)]
    pub control: RunControl,
    /// Record the run from its start into this MCAP file.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// What to record (with --record).
    #[command(flatten)]
    pub recording: RecordingArgs,
    /// With --record: also write Foxglove-viewable JSON channels (`<topic>/foxglove`, ...)
    /// into the file next to the bincode ones, as `sarex export` would add them.
    #[arg(long, requires = "record")]
    pub record_foxglove: bool,
    /// The live Foxglove view.
    #[command(flatten)]
    pub live: LiveViewArgs,
    /// Profile the run's latency from its start; print the table after the run report.
    #[command(flatten)]
    pub profiling: RunProfileArgs,
    /// After the run, draw the episode to this file, `.svg` or `.png`: the map, walls and
    /// furniture, the objects with their labels, the robot's path, what it saw, each open
    /// target's belief at the end and where each target was found (from a recording of the
    /// run: `--record FILE`, or `episode.mcap` in the run directory).
    #[arg(long, value_name = "FILE")]
    pub plot: Option<PathBuf>,
    /// The recording a replay plays, for the plot's title (set by `sarex play`).
    #[arg(skip)]
    pub replaying: Option<String>,
    /// On a pipeline whose file places its stages on hosts (`[hosts.NAME]`): run this host's
    /// stages here, linked to the other hosts' runs over Zenoh.
    #[arg(long, value_name = "NAME")]
    pub host: Option<String>,
    /// With --host: how long to wait at the start for every other host, in seconds, before
    /// failing with the missing host named (default 30).
    #[arg(long, value_name = "S", requires = "host")]
    pub wait_for_hosts: Option<f64>,
}

/// How a pipeline run is bounded, shown and parameterised (`sarex run` and `sarex play`).
#[derive(Debug, Clone, Args)]
pub struct RunControl {
    /// Step budget (default: the pipeline file's `max_steps`).
    #[arg(long)]
    pub max_steps: Option<u64>,
    /// Wall-time limit in seconds (default: the pipeline file's `wall_time_s`; none for
    /// `sarex play --loop`).
    #[arg(long)]
    pub wall_time: Option<f64>,
    /// Say so when a stage has published nothing for this many seconds after the source
    /// started, naming the stage that holds the pipeline and what it last took on each input
    /// (default 5; at least 1; 0: never).
    #[arg(long, value_name = "S")]
    pub stall_after: Option<f64>,
    /// No live status area: one status line per stage every 5 s.
    #[arg(long)]
    pub headless: bool,
    /// Keep the stages' files (summaries) in this directory instead of a temporary one.
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// A stage parameter over the file's, `stage.key=value` (value in TOML; repeatable; e.g.
    /// swap the policy).
    #[arg(long = "set", value_name = "STAGE.KEY=VALUE")]
    pub set: Vec<String>,
    /// Print the run report as JSON (every stage's state, stats and whole summary) instead
    /// of the table.
    #[arg(long)]
    pub json: bool,
}

/// `sarex run --profile ...`
#[derive(Debug, Clone, Args)]
pub struct RunProfileArgs {
    /// Profile the run's latency from its start (every data topic's sample headers) and print
    /// the table after the run report.
    #[arg(long)]
    pub profile: bool,
    /// Also write the profile as JSON to this file (implies --profile).
    #[arg(long, value_name = "FILE.json")]
    pub profile_json: Option<PathBuf>,
    /// Also plot the profile's distributions to this file, `.svg` or `.png` (implies --profile).
    #[arg(long, value_name = "FILE")]
    pub profile_plot: Option<PathBuf>,
}

impl RunProfileArgs {
    /// Whether the run is profiled.
    pub fn enabled(&self) -> bool {
        self.profile || self.profile_json.is_some() || self.profile_plot.is_some()
    }
}

/// Which topics to record, and how.
#[derive(Debug, Args)]
pub struct RecordingArgs {
    /// Topics to record, comma-separated: `stage.output`, or `stage.*` for all of a stage's
    /// (default: every stage output).
    #[arg(long, value_delimiter = ',')]
    pub topics: Vec<String>,
    /// How chunks are compressed: zstd (at level 1), zstd:LEVEL (any zstd level; its
    /// negative levels, e.g. zstd:-3, are its fastest), lz4 or none.
    #[arg(long, default_value_t = Compression::ZSTD, value_name = "zstd|zstd:LEVEL|lz4|none")]
    pub compression: Compression,
    /// Write uncompressed chunks (`--compression none`).
    #[arg(long, conflicts_with = "compression")]
    pub no_compression: bool,
}

impl RecordingArgs {
    /// What the recorder is asked to record; `foxglove`: also the derived JSON channels.
    pub fn choice(&self, foxglove: bool) -> sarex_attach::RecordingChoice {
        sarex_attach::RecordingChoice {
            topics: self.topics.clone(),
            compression: chosen(self.compression, self.no_compression),
            foxglove,
        }
    }
}

/// `--compression`, or none if `--no-compression` was given.
pub fn chosen(compression: Compression, no_compression: bool) -> Compression {
    if no_compression {
        Compression::None
    } else {
        compression
    }
}

/// `--foxglove [HOST:PORT]` of `sarex run` and `sarex play`: the live Foxglove view.
#[derive(Debug, Clone, Args)]
pub struct LiveViewArgs {
    /// Serve a live Foxglove view of the run on HOST:PORT (default 127.0.0.1:8765; port 0: any
    /// free one): the Foxglove WebSocket protocol, with the channels `sarex export` derives and
    /// each stage's stats. In Foxglove: Open connection → Foxglove WebSocket → ws://HOST:PORT.
    #[arg(long, value_name = "HOST:PORT", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    pub foxglove: Option<String>,
}

/// `sarex play`
#[derive(Debug, Args)]
pub struct PlayArgs {
    /// The recording.
    pub file: PathBuf,
    /// The pipeline to play it into: its source stage (a `sensor-bridge`) replays the file.
    #[arg(long, default_value = "pipelines/replay.toml")]
    pub pipeline: PathBuf,
    /// Speed relative to the recording (1: as recorded).
    #[arg(long, default_value_t = 1.0, conflicts_with = "as_fast_as_possible")]
    pub rate: f64,
    /// As fast as the pipeline goes, losing nothing: each frame waits for the previous
    /// frame's action.
    #[arg(long)]
    pub as_fast_as_possible: bool,
    /// Start over at the end (until Ctrl-C or --wall-time).
    #[arg(long = "loop")]
    pub looped: bool,
    /// Recorded topics to publish, comma-separated (default: all of the source's).
    #[arg(long, value_delimiter = ',')]
    pub topics: Vec<String>,
    /// Skip this many seconds at the start of the recording.
    #[arg(long, default_value_t = 0.0, value_name = "S")]
    pub start_offset: f64,
    /// A ROS 2 bag's segmentation classes: a JSON file of class names by id (an array, or an
    /// object of id → name); without it the bag's ids are taken as SAREx's own.
    #[arg(long, value_name = "FILE.json")]
    pub labels: Option<PathBuf>,
    /// Wait for Enter before the first frame (Enter again pauses and resumes).
    #[arg(long)]
    pub start_paused: bool,
    /// Limits, status display, run directory and parameter overrides.
    #[command(flatten)]
    pub control: RunControl,
    /// Record the replayed run into this MCAP file.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Topics to record with --record, comma-separated (default: every stage output).
    #[arg(long, value_delimiter = ',', requires = "record")]
    pub record_topics: Vec<String>,
    /// Profiling of the replayed run.
    #[command(flatten)]
    pub profiling: RunProfileArgs,
    /// After the replay, draw its episode to this file, `.svg` or `.png` (as `sarex run
    /// --plot`; the objects come from the recording's world truth, when it has one).
    #[arg(long, value_name = "FILE")]
    pub plot: Option<PathBuf>,
    /// The live Foxglove view.
    #[command(flatten)]
    pub live: LiveViewArgs,
}

/// `sarex record`
#[derive(Debug, Args)]
pub struct RecordArgs {
    /// The MCAP file to write.
    #[arg(short, long, value_name = "FILE.mcap")]
    pub output: PathBuf,
    /// The run to attach to (see the error listing when several run; default: the only one).
    #[arg(long, value_name = "ID")]
    pub pipeline_run: Option<String>,
    /// What to record.
    #[command(flatten)]
    pub recording: RecordingArgs,
    /// Also write Foxglove-viewable JSON channels (`<topic>/foxglove`, ...) next to the
    /// bincode ones, as `sarex export` would add them.
    #[arg(long)]
    pub foxglove: bool,
}

/// `sarex stage KIND --config FILE`: what the launcher runs for every built-in stage.
#[derive(Debug, Args)]
pub struct StageCommand {
    /// The stage kind (sensor-bridge, segmentation-adapter, semantic, valuemap, policy).
    pub kind: String,
    /// The stage's configuration, as `sarex run` writes it: `<run-dir>/config/<stage>.json`
    /// (kept with `sarex run --run-dir DIR`, to start one stage again by hand).
    #[arg(long)]
    pub config: PathBuf,
}

/// `sarex info`
#[derive(Debug, Args)]
pub struct InfoArgs {
    /// The MCAP file.
    pub file: PathBuf,
    /// Print the report as JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

/// `sarex profile`
#[derive(Debug, Args)]
pub struct ProfileArgs {
    /// A recording to profile; without it, attach to a running pipeline until Ctrl-C or the
    /// run's end.
    #[arg(value_name = "FILE.mcap")]
    pub file: Option<PathBuf>,
    /// The run to attach to (see the error listing when several run; default: the only one).
    #[arg(long, value_name = "ID", conflicts_with = "file")]
    pub pipeline_run: Option<String>,
    /// Print the final report as JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Plot the distributions to this file at the end, `.svg` or `.png`.
    #[arg(long, value_name = "FILE")]
    pub plot: Option<PathBuf>,
    /// End-to-end deadline in ms: later samples count as late (default: the period of a
    /// realtime sensor, else none).
    #[arg(long, value_name = "MS")]
    pub deadline_ms: Option<f64>,
}

/// `sarex export`
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The MCAP recording to read.
    pub file: PathBuf,
    /// The file to write: an MCAP file, or JSON lines with --jsonl (optional with --plot).
    #[arg(short, long, required_unless_present = "plot")]
    pub output: Option<PathBuf>,
    /// Draw the recorded episode to this file, `.svg` or `.png`: the map, the objects with
    /// their labels (from the recording's world truth), the path, the looks, the beliefs at
    /// the end and each target's outcome (what the recording lacks, the legend says).
    #[arg(long, value_name = "FILE")]
    pub plot: Option<PathBuf>,
    /// Topics to export, comma-separated: `stage.output`, or `stage.*` (default: all; the plot
    /// reads the topics it needs whatever this says).
    #[arg(long, value_delimiter = ',')]
    pub topics: Vec<String>,
    /// Write one JSON object per message instead of an MCAP file.
    #[arg(long, requires = "output")]
    pub jsonl: bool,
    /// With --jsonl: add each message's `log_time_ns` (off by default, so two runs of one
    /// seed export the same lines).
    #[arg(long, requires = "jsonl")]
    pub times: bool,
    /// Write a ROS 2 bag (rosbag2 MCAP: `ros2msg` schemas, CDR): the sensor topics as
    /// `sensor_msgs` images and camera info, the pose as `/tf` and `/robot_pose`, the map as
    /// `nav_msgs/OccupancyGrid`, the actions as `geometry_msgs/TwistStamped` on `/cmd_vel`.
    #[arg(long, requires = "output", conflicts_with_all = ["jsonl", "topics"])]
    pub ros2: bool,
    /// How the output's chunks are compressed: zstd (at level 1), zstd:LEVEL (e.g. zstd:-3),
    /// lz4 or none.
    #[arg(
        long,
        default_value_t = Compression::ZSTD,
        value_name = "zstd|zstd:LEVEL|lz4|none",
        conflicts_with = "jsonl"
    )]
    pub compression: Compression,
    /// Write uncompressed chunks (`--compression none`).
    #[arg(long, conflicts_with_all = ["jsonl", "compression"])]
    pub no_compression: bool,
    /// Accept a partial export of a damaged recording: what was lost is still reported (count
    /// and byte offset), as a warning, and the exit status is 0.
    #[arg(long)]
    pub keep_going: bool,
}

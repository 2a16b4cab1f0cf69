//! `ofpid gains`: the paper's stability conditions (20)-(24) for a robot and its gains.
//!
//! * `ofpid gains check`: a table of every condition with its two sides, its margin and the
//!   verdict (both OCR readings of (22) and (23)).
//! * `ofpid gains design [--settle S | --stiffness K1,K2,...]`: certified gains, printed as a
//!   complete TOML configuration that `ofpid simulate --config` accepts.
//!
//! `check` and `design` take any robot of 1 to 12 joints, the paper's arm or a URDF chain
//! (`[plant] urdf`): the joint count comes from the configuration (`dispatch_joints!`). Where
//! a grid over the torus is cheap (two joints) the bounds are certified; for more joints they
//! are the worst of seeded random states, and every output says that this is an estimate,
//! not a certificate (exit status 3). `montecarlo`, `merge` and `tradeoff` take the
//! same robots, dispatched the same way; gains they design on sampled bounds are labelled NOT
//! CERTIFIED (estimate) in their reports, and `--gains paper` is refused for any robot but
//! the paper's arm.
//! * `ofpid gains montecarlo`: many random initial states (positions on the whole circle,
//!   velocities up to 10 rad/s), on all cores; `--shard K/N --jsonl FILE` runs one part of
//!   the study on one machine, and `ofpid gains merge` combines the parts into the report
//!   one run gives.
//! * `ofpid gains tradeoff`: certified gains (an estimate beyond two joints) for a range of
//!   stiffnesses.
//!
//! Every subcommand reads its configuration as `ofpid simulate` does: `--preset NAME`,
//! `--config FILE` (its settings change the preset), `--set SECTION.FIELD=VALUE`, then
//! `--coulomb`/`--no-coulomb` and `--qd Q1,Q2,...` (one value per joint).
//!
//! * `ofpid gains sampled`: the loop as it runs, sampled at `T` (linearised, local): the
//!   spectral radius per configuration and the largest stable `T` (`--json` for all figures).
//!
//! The conditions are those of the continuous-time proof: no Coulomb friction, no torque
//! clamping. `check` adds the sampled-data analysis at `T` and simulations at `T` with the
//! torque limits on; `design` returns only gains stable at `T` and within the limits on the
//! configured move (`cli/src/sampled.rs`, `ofpid_gains::{sampled, period}`). See
//! `docs/gains.md` for the finding on the paper's own example.
//!
//! All the computing is in `ofpid-gains`; this module parses, calls it and prints.
//! Exit status of `check`: 0 certified, 1 not certified (the table is still printed), 2 error,
//! 3 every condition holds at the sampled states but the bounds are an estimate (not
//! certified). `design` exits 0 only with certified gains, 3 with gains that rest on an
//! estimate (printed, labelled), else 1 with the reason (a `--settle` target not met
//! included). A bad flag or flag value (e.g. `--settle -1`, or a size beyond the caps of
//! `ofpid_gains::limits`) exits 2 with a sentence, as for every `ofpid` command.
//!
//! Every subcommand does bounded work: sizes beyond `ofpid_gains::limits` are refused before
//! anything is allocated, the simulations keep no trace, a diverging simulation is stopped
//! (`[simulation] error_bound`, `max_steps`), and long computations show a progress bar or a
//! spinner when stderr is a terminal.

use crate::preset::Preset;
use crate::sampled;
use crate::simulate::{parse_qd, Positions};
use crate::source::ConfigArgs;
use anyhow::{bail, Context};
use clap::{Args, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use ofpid_core::{RegulatorConfig, Vector};
use ofpid_gains::limits::TooLarge;
use ofpid_gains::period::{self, Candidate, Deployment, PeriodDesignError};
use ofpid_gains::shards::{self, Part, Shard};
use ofpid_gains::{
    bounds, studies, Basis, Binding, Condition, Conditions, Design, Evidence, GravityEval,
    GridSpec, MonteCarlo, MonteCarloSpec, SampledBounds, Sampling, Wishes,
};
use ofpid_plant::{ArmParams, Plant};
use ofpid_setup::{Config, RobotPlant, Setup};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::io::{BufReader, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Arguments of `ofpid gains`.
#[derive(Debug, Args)]
pub struct GainsArgs {
    #[command(subcommand)]
    command: GainsCommand,
}

#[derive(Debug, Subcommand)]
enum GainsCommand {
    /// Print a table of conditions (20)-(24) for the gains and the robot of a configuration.
    #[command(after_help = CHECK_EXIT)]
    Check(CheckArgs),
    /// Propose gains that satisfy (20)-(24); prints a TOML configuration for `simulate`.
    #[command(after_help = DESIGN_EXIT)]
    Design(DesignArgs),
    /// Random initial states: do they all converge? (`--shard K/N --jsonl FILE` for one part.)
    #[command(after_help = MONTECARLO_EXIT)]
    Montecarlo(MonteCarloArgs),
    /// Combine the JSON-lines parts of a sharded `gains montecarlo` into its report.
    #[command(after_help = MERGE_EXIT)]
    Merge(MergeArgs),
    /// Certified gains (beyond two joints an estimate) for a range of stiffnesses: simulated
    /// settling time against peak torque.
    Tradeoff(TradeoffArgs),
    /// The loop as it runs: stability sampled at T (linearised, local) and the largest stable T.
    #[command(after_help = SAMPLED_EXIT)]
    Sampled(SampledArgs),
}

/// `ofpid gains sampled --help`: what it computes and the exit statuses.
const SAMPLED_EXIT: &str =
    "The regulator as implemented (its discretisation, the dirty-derivative \
filter and the saturated integral at T), the torque held over each period (and delayed by the \
bus's sample where [can] is configured), the robot linearised at q_d (M, dG/dq, D; Coulomb \
friction left out) and, frozen, at the start and the quarter points of the move. Prints the \
discrete closed loop's spectral radius per configuration and the largest stable T (scan and \
bisection). This is local: small errors decay at this T; it proves nothing about large ones.\n\n\
Exit status: 0 if stable at T everywhere analysed (and G(q_d) within the torque limits), 1 if \
not, 2 on an error.";

#[derive(Debug, Args)]
struct SampledArgs {
    #[command(flatten)]
    source: Source,
    /// Print the analysis as JSON (every figure at full precision, the linearisations too).
    #[arg(long)]
    json: bool,
}

/// `ofpid gains check --help`: the exit statuses, like `cmp` and `diff`.
const CHECK_EXIT: &str =
    "Any robot of 1 to 12 joints (the paper's arm or [plant] urdf = FILE). Where the grid over the \
torus is cheap (two joints at --points 181) the bounds are proven (grid values plus margins from \
derivative bounds); for more joints they are the worst of --samples random states on the whole \
torus (seed --seed), refined by a local search, an estimate that is not a certificate: the verdict \
then reads NOT CERTIFIED (estimate). The conditions are for the continuous-time loop: the check \
then analyses the loop as it runs, sampled at T with the torque held and the bus's delay, \
linearised at q_d (local), and simulates it at T with the torque limits on from the configured \
start and --starts seeded random ones (evidence). YES needs the proven conditions and local \
stability at T, and no diverging run.\n\nExit status: 0 if the gains are \
certified (YES), 1 if a condition fails or the loop is unstable at T (NO; the table is still printed), 2 on an error (bad \
configuration, unreadable file, bad flag value), 3 if every condition holds at the sampled states \
but the bounds are an estimate (NOT CERTIFIED).";

/// `ofpid gains design --help`: the exit statuses.
const DESIGN_EXIT: &str = "The design is for the T it will run at: of at most 14 candidate \
designs (the wished one first, then the lightest joints' Kp lowered first, a smaller Kd, a softer \
stiffness) the first is returned whose sampled-data loop is stable at T with the largest stable T \
at least --period-margin times T, and whose configured move, simulated at T with the torque \
limits on, never reaches a limit (and meets --settle). T and the limits are kept in the output.\n\n\
Exit status: 0 with certified gains; 3 with gains designed on sampled \
bounds (more joints than a grid affords: the TOML says NOT CERTIFIED (estimate)); 1 if no gains can be designed \
(the reason is printed, e.g. a joint without viscous damping, for which condition (20) never holds), \
if a --settle target is not met in simulation by any of the (at most 8) designs tried (the \
sentence names the target and the best design found; no configuration is printed), or on any \
other error; 2 on a bad flag or flag value (e.g. --settle -1, or a size beyond the caps of \
docs/gains.md, Bounded work).";

/// `ofpid gains montecarlo --help`: sharding and the exit statuses.
const MONTECARLO_EXIT: &str =
    "On many machines: run N copies with --shard K/N --jsonl part-K.jsonl \
(K = 0..N-1, e.g. $SLURM_ARRAY_TASK_ID of `sbatch --array=0-3`, or $JOB_COMPLETION_INDEX of a \
Kubernetes indexed Job), each on all its cores, then `ofpid gains merge part-*.jsonl`. Run i \
belongs to shard i mod N and its initial state depends only on (--seed, i), so the merged report \
is the one a single run prints.\n\nExit status: 0 on success; 1 on an error, or with \
--require-all if a run did not converge (a run that diverges is one that did not); 2 on a bad \
flag or flag value (a --substep longer than T or shorter than T / [simulation] max_steps, more \
than 10^9 samples x substeps per sample in all).";

/// `ofpid gains merge --help`: the exit statuses.
const MERGE_EXIT: &str =
    "The parts must be of one study (same settings, joint count, gains, robot and setpoint) \
and hold every run exactly once; else merge names the part and the run and prints no report.\n\n\
Exit status: 0 on success; 1 if the parts are incomplete, duplicated, mixed or unreadable, or \
with --require-all if a run did not converge; 2 on a bad flag.";

/// Where the gains and the robot come from: as for `ofpid simulate`.
#[derive(Debug, Args)]
struct Source {
    /// `--preset` [default: paper], `--config`, `--set`.
    #[command(flatten)]
    source: ConfigArgs,
    /// Keep the robot's Coulomb friction [default: `[plant] coulomb` of the configuration; the
    /// presets have it].
    #[arg(long, overrides_with = "no_coulomb")]
    coulomb: bool,
    /// Leave out the robot's Coulomb friction (the model of the proof).
    #[arg(long, overrides_with = "coulomb")]
    no_coulomb: bool,
    /// Desired joint positions q_d [rad], one per joint, e.g. `0.785,1.571` or `pi/4,pi/2`
    /// [default: the configuration's; the presets: pi/4,pi/2].
    #[arg(long, value_name = "Q1,Q2,...", value_parser = parse_qd, allow_hyphen_values = true)]
    qd: Option<Positions>,
}

impl Source {
    /// The joint count of the configuration (1 to 12 are dispatched).
    fn joints(&self) -> anyhow::Result<usize> {
        self.source.joints(Preset::Paper)
    }

    /// The configuration: preset, file, `--set`, then the flags; resolved (the URDF read).
    fn load<const N: usize>(&self) -> anyhow::Result<Setup<N>> {
        let mut cfg = self.source.config::<N>(Preset::Paper)?;
        if self.coulomb {
            cfg.plant.coulomb = true;
        }
        if self.no_coulomb {
            cfg.plant.coulomb = false;
        }
        if let Some(Positions(qd)) = &self.qd {
            if qd.len() != N {
                bail!(
                    "--qd: {} position{} given, expected {N}: one per joint",
                    qd.len(),
                    if qd.len() == 1 { "" } else { "s" }
                );
            }
            cfg.controller.setpoint = Vector::<N>::from_column_slice(qd);
        }
        self.source.resolve(cfg)
    }
}

/// Grid or random states for the bounds when the grid is too large (more than two joints).
#[derive(Debug, Args)]
struct SamplingArgs {
    /// Random states on the torus when a grid is too large (more than 2 10^5 points, with
    /// three joints or more): the bounds are then the worst state found (after a local search
    /// from the worst samples), an estimate.
    #[arg(long, value_name = "N", default_value_t = Sampling::DEFAULT_SAMPLES, value_parser = parse_runs, allow_hyphen_values = true)]
    samples: usize,
    /// Seed of the random states.
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = parse_seed, allow_hyphen_values = true)]
    seed: u64,
}

impl SamplingArgs {
    fn sampling(&self, points: usize) -> Sampling {
        Sampling {
            samples: self.samples,
            seed: self.seed,
            ..Sampling::new(points)
        }
    }
}

/// Grid resolution for (23)/(24).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ValueEnum)]
enum Grid {
    /// About 10^4 points: quick.
    Coarse,
    /// About 10^5 points.
    #[default]
    Default,
    /// About 4 10^5 points.
    Fine,
}

impl Grid {
    fn spec(self) -> GridSpec {
        match self {
            Grid::Coarse => GridSpec::COARSE,
            Grid::Default => GridSpec::DEFAULT,
            Grid::Fine => GridSpec {
                torus: 361,
                uniform: 481,
                near_zero: 80,
            },
        }
    }
}

#[derive(Debug, Args)]
struct CheckArgs {
    #[command(flatten)]
    source: Source,
    /// Grid of dq for (23)/(24).
    #[arg(long, value_enum, default_value_t = Grid::Default)]
    grid: Grid,
    /// Grid points per joint over [0, 2 pi) for the bounds of M and C (used while
    /// points^joints is at most 2 10^5, and always for one or two joints; else --samples
    /// random states).
    #[arg(long, value_name = "N", default_value_t = 181, value_parser = parse_points, allow_hyphen_values = true)]
    points: usize,
    #[command(flatten)]
    sampling: SamplingArgs,
    /// Seeded random starts (besides the configured one) simulated at T with the torque
    /// limits on, for the configured duration each (seed --seed); 0 for the configured start
    /// only.
    #[arg(long, value_name = "N", default_value_t = 4, value_parser = parse_starts, allow_hyphen_values = true)]
    starts: usize,
}

/// Random starts of the nonlinear check: at most this many (each a whole simulated run).
const MAX_STARTS: usize = 1000;

fn parse_period_margin(s: &str) -> Result<f64, String> {
    let x = parse_number(s)?;
    if x.is_finite() && (1.0..=1000.0).contains(&x) {
        Ok(x)
    } else {
        Err(format!("must be a number from 1 to 1000, got {s}"))
    }
}

fn parse_starts(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if n <= MAX_STARTS => Ok(n),
        _ => Err(format!(
            "must be a whole number from 0 to {MAX_STARTS}, got {s}"
        )),
    }
}

#[derive(Debug, Args)]
struct DesignArgs {
    /// The configuration to design for: its arm, setpoint, sampling period, start position
    /// `[simulation] initial_q` and saturation.
    #[command(flatten)]
    source: Source,
    /// Wanted settling time to 0.01 rad of the nominal move [s], verified by simulation on the
    /// arm as configured (with its Coulomb friction unless --no-coulomb).
    #[arg(long, value_name = "S", conflicts_with = "stiffness", value_parser = parse_positive, allow_hyphen_values = true)]
    settle: Option<f64>,
    /// Wanted stiffness Kp + Ki per joint [N m/rad], one per joint [default: 155 for every
    /// joint, as in the paper].
    #[arg(long, value_name = "K1,K2,...", value_parser = parse_values, allow_hyphen_values = true)]
    stiffness: Option<Values>,
    /// Torque limits per joint [N m], one per joint, besides the configuration's own (the
    /// tighter of each applies): the designed gains never need more on the configured move
    /// (checked by simulation), and the limits are written into the designed configuration.
    #[arg(long, value_name = "T1,T2,...", value_parser = parse_values, allow_hyphen_values = true)]
    torque_limit: Option<Values>,
    /// The largest stable sample period of the designed gains must be at least this many
    /// times the configured T [1], >= 1.
    #[arg(long, value_name = "F", default_value_t = 1.25, value_parser = parse_period_margin, allow_hyphen_values = true)]
    period_margin: f64,
    /// Damping ratio of the fast mode [1].
    #[arg(long, value_name = "ZETA", default_value_t = 1.0, value_parser = parse_positive, allow_hyphen_values = true)]
    damping: f64,
    /// lambda as a fraction of the largest value (20) allows [1], in (0, 1).
    #[arg(long, value_name = "F", default_value_t = 0.9, value_parser = parse_fraction, allow_hyphen_values = true)]
    lambda_fraction: f64,
    /// Write the TOML to this file instead of stdout.
    #[arg(long, value_name = "FILE.toml")]
    out: Option<PathBuf>,
    #[command(flatten)]
    sampling: SamplingArgs,
}

/// Which gains a Monte Carlo run uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum McGains {
    /// Designed as `ofpid gains design --settle S` does for the configuration (see `--settle`);
    /// beyond two joints on sampled bounds, an estimate (NOT CERTIFIED).
    Designed,
    /// The paper's gains (Ki = diag(150, 15)) with the configuration's setpoint (the paper's
    /// two-link arm only).
    Paper,
    /// The paper's other reading (Kp = diag(150, 15)) with the configuration's setpoint (the
    /// paper's two-link arm only).
    PaperKp150,
    /// The `[controller]` of the configuration (preset, `--config`, `--set`).
    Config,
}

impl McGains {
    fn name(self) -> String {
        self.to_possible_value()
            .map_or_else(String::new, |v| v.get_name().to_string())
    }
}

#[derive(Debug, Args)]
struct MonteCarloArgs {
    /// The robot (and, with `--gains config`, the gains) to run: the arm or a URDF chain of
    /// 1 to 12 joints.
    #[command(flatten)]
    source: Source,
    /// Gains to test.
    #[arg(long, value_enum, default_value_t = McGains::Designed)]
    gains: McGains,
    /// Settling target of the designed gains [s].
    #[arg(long, value_name = "S", default_value_t = 3.0, value_parser = parse_positive, allow_hyphen_values = true)]
    settle: f64,
    /// Number of random initial states.
    #[arg(long, value_name = "N", default_value_t = 200, value_parser = parse_runs, allow_hyphen_values = true)]
    runs: usize,
    /// Seed of the initial states (run i uses its own seed from this and i).
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = parse_seed, allow_hyphen_values = true)]
    seed: u64,
    /// Largest initial speed per joint [rad/s].
    #[arg(long, value_name = "V", default_value_t = 10.0, value_parser = parse_non_negative, allow_hyphen_values = true)]
    max_speed: f64,
    /// Simulated horizon per run [s].
    #[arg(long, value_name = "S", default_value_t = 120.0, value_parser = parse_positive, allow_hyphen_values = true)]
    horizon: f64,
    /// Fixed RK4 substep of each run [s].
    #[arg(long, value_name = "S", default_value_t = 1e-3, value_parser = parse_positive, allow_hyphen_values = true)]
    substep: f64,
    /// Convergence tolerance on |q - q_d| [rad].
    #[arg(long, value_name = "RAD", default_value_t = 1e-3, value_parser = parse_positive, allow_hyphen_values = true)]
    tol: f64,
    /// Run only shard K of N (K = 0..N-1): the runs i with i mod N = K. Needs --jsonl.
    #[arg(
        long,
        value_name = "K/N",
        requires = "jsonl",
        allow_hyphen_values = true
    )]
    shard: Option<Shard>,
    /// Write every run as a JSON line to FILE (`-`: stdout, the report then goes to stderr).
    #[arg(long, value_name = "FILE")]
    jsonl: Option<PathBuf>,
    /// Exit with an error unless every run converges.
    #[arg(long)]
    require_all: bool,
}

#[derive(Debug, Args)]
struct MergeArgs {
    /// The parts, written by `ofpid gains montecarlo --shard K/N --jsonl FILE` (`-`: stdin).
    #[arg(value_name = "PART.jsonl", required = true)]
    parts: Vec<PathBuf>,
    /// Also write the merged runs as one JSON-lines file (shard 0/1), `-` for stdout.
    #[arg(long, value_name = "FILE")]
    jsonl: Option<PathBuf>,
    /// Exit with an error unless every run converged.
    #[arg(long)]
    require_all: bool,
}

#[derive(Debug, Args)]
struct TradeoffArgs {
    /// The configuration to start from (robot, setpoint, start, sampling period).
    #[command(flatten)]
    source: Source,
    /// Stiffnesses Kp + Ki to try [N m/rad], one row each: a number K for every joint, or
    /// one per joint as K1:K2:...:KN; (23)/(24) may raise them [default: joint 1 at 155, 500,
    /// 1000, 1500, 2000, 2500, 3000, the other joints at the paper's 155].
    #[arg(
        long,
        value_name = "K|K1:K2:...,...",
        value_delimiter = ',',
        value_parser = parse_stiffness_row,
        allow_hyphen_values = true
    )]
    stiffness: Option<Vec<Values>>,
    /// Simulated time per case [s].
    #[arg(long, value_name = "S", default_value_t = 120.0, value_parser = parse_positive, allow_hyphen_values = true)]
    duration: f64,
    /// Integrate with fixed RK4 substeps of at most this [s] [default: the configuration's
    /// integrator, adaptive unless it sets integrator = "fixed-rk4"].
    #[arg(long, value_name = "S", value_parser = parse_positive, allow_hyphen_values = true)]
    substep: Option<f64>,
}

fn parse_number(s: &str) -> Result<f64, String> {
    s.trim()
        .parse::<f64>()
        .map_err(|_| format!("{s:?} is not a number"))
}

fn parse_positive(s: &str) -> Result<f64, String> {
    let x = parse_number(s)?;
    if x.is_finite() && x > 0.0 {
        Ok(x)
    } else {
        Err(format!("must be a finite number > 0, got {s}"))
    }
}

fn parse_non_negative(s: &str) -> Result<f64, String> {
    let x = parse_number(s)?;
    if x.is_finite() && x >= 0.0 {
        Ok(x)
    } else {
        Err(format!("must be a finite number >= 0, got {s}"))
    }
}

fn parse_fraction(s: &str) -> Result<f64, String> {
    let x = parse_number(s)?;
    if x > 0.0 && x < 1.0 {
        Ok(x)
    } else {
        Err(format!(
            "must be a number strictly between 0 and 1, got {s}"
        ))
    }
}

fn parse_runs(s: &str) -> Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(n) if n > 0 => Ok(n),
        _ => Err(format!("must be a whole number > 0, got {s}")),
    }
}

fn parse_points(s: &str) -> Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(n) if n >= 2 => Ok(n),
        _ => Err(format!("must be a whole number >= 2, got {s}")),
    }
}

fn parse_seed(s: &str) -> Result<u64, String> {
    s.trim()
        .parse::<u64>()
        .map_err(|_| format!("must be a whole number from 0 to {}, got {s}", u64::MAX))
}

/// Positive values, one per joint (N m/rad or N m).
#[derive(Debug, Clone, PartialEq)]
struct Values(Vec<f64>);

impl Values {
    /// The values as a vector of `N`, or an error naming the flag.
    fn joints<const N: usize>(&self, flag: &str) -> anyhow::Result<Vector<N>> {
        if self.0.len() != N {
            bail!(
                "{flag}: {} value{} given, expected {N}: one per joint",
                self.0.len(),
                if self.0.len() == 1 { "" } else { "s" }
            );
        }
        Ok(Vector::<N>::from_column_slice(&self.0))
    }
}

/// One row of `tradeoff --stiffness`: `K` or `K1:K2:...` (N m/rad).
fn parse_stiffness_row(s: &str) -> Result<Values, String> {
    s.split(':')
        .map(parse_positive)
        .collect::<Result<Vec<f64>, String>>()
        .map(Values)
}

fn parse_values(s: &str) -> Result<Values, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| {
            x.trim()
                .parse::<f64>()
                .map_err(|_| format!("{x:?} is not a number"))
        })
        .collect::<Result<_, _>>()?;
    if v.iter().all(|x| x.is_finite() && *x > 0.0) {
        Ok(Values(v))
    } else {
        Err(format!(
            "want finite numbers > 0, one per joint, as A,B,..., got {s}"
        ))
    }
}

/// Runs `ofpid gains ...`. `check` reports its own errors and gives the exit status 0
/// (certified), 1 (not certified) or 2 (error); the other subcommands give 0 on success and
/// leave their errors to the caller.
pub fn run(args: &GainsArgs) -> anyhow::Result<ExitCode> {
    match &args.command {
        GainsCommand::Check(a) => Ok(match check(a) {
            Ok(Verdict::Certified) => ExitCode::SUCCESS,
            Ok(Verdict::Fails) => ExitCode::from(1),
            Ok(Verdict::Estimate) => ExitCode::from(ESTIMATE_EXIT),
            Err(e) => {
                eprintln!("error: {e:#}");
                ExitCode::from(2)
            }
        }),
        GainsCommand::Design(a) => refusal_exits_2(design(a)),
        GainsCommand::Montecarlo(a) => refusal_exits_2(montecarlo(a).map(|()| ExitCode::SUCCESS)),
        GainsCommand::Merge(a) => merge(a).map(|()| ExitCode::SUCCESS),
        GainsCommand::Tradeoff(a) => refusal_exits_2(tradeoff(a).map(|()| ExitCode::SUCCESS)),
        GainsCommand::Sampled(a) => Ok(match sampled_cmd(a) {
            Ok(true) => ExitCode::SUCCESS,
            Ok(false) => ExitCode::from(1),
            Err(e) => {
                eprintln!("error: {e:#}");
                ExitCode::from(2)
            }
        }),
    }
}

/// A flag value the command refuses once it knows the configuration (a size beyond a cap of
/// `ofpid_gains::limits`, a substep that does not fit `T`): like a bad flag value, exit 2.
#[derive(Debug)]
struct Refused(String);

impl std::fmt::Display for Refused {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Refused {}

/// Prints a refusal ([`Refused`], a size beyond a cap) and gives exit status 2, as for a bad
/// flag value; other results pass through.
fn refusal_exits_2(r: anyhow::Result<ExitCode>) -> anyhow::Result<ExitCode> {
    match r {
        Err(e)
            if e.chain().any(|c| {
                c.is::<Refused>()
                    || c.is::<TooLarge>()
                    || matches!(
                        c.downcast_ref(),
                        Some(ofpid_gains::DesignError::TooLarge(_))
                    )
            }) =>
        {
            eprintln!("error: {e:#}");
            Ok(ExitCode::from(2))
        }
        r => r,
    }
}

/// `ofpid gains sampled`: whether the loop is stable at T.
fn sampled_cmd(a: &SampledArgs) -> anyhow::Result<bool> {
    let n = a.source.joints()?;
    ofpid_setup::dispatch_joints!(n, sampled_joints(a), bad_joints(n))
}

fn sampled_joints<const N: usize>(a: &SampledArgs) -> anyhow::Result<bool> {
    let setup = a.source.load::<N>()?;
    let analysis = sampled::analysis(&setup, setup.controller())?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&analysis)?);
    } else {
        print!("{}", sampled::fmt_analysis(&analysis));
    }
    Ok(analysis.stable())
}

/// Exit status of `check` and `design` when the verdict rests on a sampled estimate.
const ESTIMATE_EXIT: u8 = 3;

/// What `check` found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Verdict {
    /// Every condition holds on certified bounds.
    Certified,
    /// A condition fails.
    Fails,
    /// Every condition holds at the sampled states: an estimate, not a certificate.
    Estimate,
}

impl Verdict {
    fn of(c: &Conditions) -> Self {
        if c.certified() {
            Verdict::Certified
        } else if c.all_hold() {
            Verdict::Estimate
        } else {
            Verdict::Fails
        }
    }
}

/// `a, b, ...` with `prec` decimals (`None`: as Rust prints the number).
fn list(v: &[f64], prec: Option<usize>) -> String {
    let items: Vec<String> = v
        .iter()
        .map(|x| match prec {
            Some(p) => format!("{x:.p$}"),
            None => format!("{x}"),
        })
        .collect();
    items.join(", ")
}

fn fmt_bounds<const N: usize>(b: &SampledBounds<N>, plant: &RobotPlant<N>) -> String {
    let closed = plant.arm_params().map(|p| bounds::arm_bounds_analytic(&p));
    let mut s = String::new();
    let bb = &b.bounds;
    let bracket = |x: f64| closed.map_or(String::new(), |_| format!(" [{x:.5}]"));
    let (lo, hi, cm) = closed.unwrap_or((0.0, 0.0, 0.0));
    let _ = match b.basis {
        Basis::Grid { points } if N == 2 => writeln!(
            s,
            "robot bounds ({points}x{points} grid over the torus, proven margins included{}):",
            if closed.is_some() {
                "; closed form in brackets"
            } else {
                ""
            }
        ),
        Basis::Grid { points } => writeln!(
            s,
            "robot bounds (certified grid bound: {points}^{N} grid over the torus, proven margins included):"
        ),
        Basis::Sampled { samples, seed } => writeln!(
            s,
            "robot bounds (sampled estimate, NOT a certificate: the worst of {samples} random states on the whole torus [-pi, pi)^{N}, seed {seed}, refined by a local search from the worst samples, no margins{}):",
            if closed.is_some() {
                "; closed form in brackets"
            } else {
                ""
            }
        ),
    };
    let _ = writeln!(
        s,
        "  lambda_m(M) = {:.5} kg m^2{}   lambda_M(M) = {:.5} kg m^2{}",
        bb.mass_min,
        bracket(lo),
        bb.mass_max,
        bracket(hi)
    );
    let _ = writeln!(
        s,
        "  C_M = {:.5} kg m^2{}   D = diag({}) N m s",
        bb.coriolis,
        bracket(cm),
        list(bb.viscous.as_slice(), None)
    );
    let gg = &b.gravity_gradient;
    let _ = match gg.basis {
        Basis::Grid { .. } => writeln!(
            s,
            "  |dG/dq|_2 <= {:.4} N m/rad (gravity gradient: grid maximum {:.4} at q = [{}] rad, plus the proven margin)",
            gg.bound,
            gg.sampled,
            list(gg.at.as_slice(), Some(3))
        ),
        Basis::Sampled { samples, .. } => writeln!(
            s,
            "  |dG/dq|_2 = {:.4} N m/rad (gravity gradient: on {samples} samples, an estimate: the largest found, at q = [{}] rad)",
            gg.bound,
            list(gg.at.as_slice(), Some(3))
        ),
    };
    if let Basis::Sampled { .. } = b.basis {
        for (what, at) in [
            ("lambda_m(M)", &b.mass_min_at),
            ("lambda_M(M)", &b.mass_max_at),
            ("C_M", &b.coriolis_at),
        ] {
            let _ = writeln!(
                s,
                "  worst state found for {what}: q = [{}] rad",
                list(at.as_slice(), Some(3))
            );
        }
    }
    if let Some(u) = plant.urdf() {
        let limited: Vec<String> = u
            .joint_names()
            .iter()
            .zip(u.limits())
            .filter(|(_, l)| l.lower.is_finite() || l.upper.is_finite())
            .map(|(n, l)| format!("{n} [{}, {}]", l.lower, l.upper))
            .collect();
        if !limited.is_empty() {
            let _ = writeln!(
                s,
                "  note: the URDF's position limits ({} rad) are not used: the whole torus is sampled, a superset of the reachable states, so the bounds cover every reachable state but may be loose",
                limited.join(", ")
            );
        }
    }
    s
}

/// The verdict of one row. A row that rests on random states (`samples`: how many) holds
/// only on them: `holds on 2000 samples (estimate)`. A failure at a sample is a real one.
fn verdict(c: &Condition, samples: Option<usize>) -> String {
    match (c.holds(), samples) {
        (false, _) => "FAILS".to_string(),
        (true, None) => "holds".to_string(),
        (true, Some(n)) => format!("holds on {n} samples (estimate)"),
    }
}

/// How many random states a row rests on (`None`: proven): (21) involves only the gains,
/// (20) and (22) the bounds of `M` and `C`, (23)/(24) the gravity figures.
fn row_samples(row: &Condition, bounds: &Basis, gravity: &Basis) -> Option<usize> {
    let basis = match row.name {
        "(21)" => return None,
        "(23)" | "(23) with 1/2" | "(24)" => gravity,
        _ => bounds,
    };
    match *basis {
        Basis::Grid { .. } => None,
        Basis::Sampled { samples, .. } => Some(samples),
    }
}

/// The conditions as a text table; `bounds` is what the bounds of `M` and `C` rest on,
/// `gravity` how (23)/(24) were evaluated.
fn table<const N: usize>(
    c: &Conditions,
    cfg: &RegulatorConfig<N>,
    bounds: &Basis,
    gravity: &GravityEval,
) -> String {
    let mut s = String::new();
    let l = &c.lemma;
    let _ = writeln!(
        s,
        "Lemma 1 (alpha = {}, beta = {}, delta = {}): b = {:.5}, kappa = {:.5}, max s' = {:.5}",
        cfg.alpha, cfg.beta, cfg.delta, l.b, l.kappa, l.max_slope
    );
    let _ = writeln!(
        s,
        "c0 = sqrt(n) C_M beta^alpha + lambda_M(M) max s' = {:.4}; (20) allows lambda < {:.5}",
        c.c0, c.lambda_max
    );
    let qd = list(cfg.setpoint.as_slice(), Some(4));
    let estimate = match *gravity {
        GravityEval::Grid(_) => {
            let _ = writeln!(
                s,
                "(23)/(24) for q_d = [{qd}] rad over all dq (grid + analytic tail, with proven margins between the grid points: a' and a are lower bounds, at most 2 % below the grid's minimum; a figure that fails is the worst grid point)"
            );
            false
        }
        GravityEval::Sampled { samples, seed, .. } => {
            let _ = writeln!(
                s,
                "(23)/(24) for q_d = [{qd}] rad over all dq (sampled estimate, NOT a certificate: G and U at {samples} random states on the torus, dq on every single-joint grid line and at {samples} random points of the box, seed {seed}, the worst refined by a local search, analytic tail; a' and a are the worst found)"
            );
            true
        }
    };
    let _ = writeln!(
        s,
        "{:<15} {:>12} {:>4} {:>12} {:>12} {:>7}  reading",
        "condition", "left", "", "right", "margin", "verdict"
    );
    for row in c.rows() {
        let op = if row.strict { ">" } else { ">=" };
        let gravity_row = matches!(row.name, "(23)" | "(23) with 1/2" | "(24)");
        let where_ = if gravity_row && (estimate || row.lhs < row.rhs || !row.holds()) {
            format!(
                " worst at dq = [{}] rad",
                list(&row.at[..N.min(row.at.len())], Some(3))
            )
        } else {
            String::new()
        };
        let _ = writeln!(
            s,
            "{:<15} {:>12.5} {:>4} {:>12.5} {:>12.5} {:>7}  {}{}",
            row.name,
            row.lhs,
            op,
            row.rhs,
            row.margin(),
            verdict(row, row_samples(row, bounds, &gravity.basis())),
            row.what,
            where_
        );
    }
    let word = match Verdict::of(c) {
        Verdict::Certified => "YES".to_string(),
        Verdict::Fails if c.evidence == Evidence::Estimate => {
            "NO (a condition fails; some figures are sampled estimates)".to_string()
        }
        Verdict::Fails => "NO".to_string(),
        Verdict::Estimate => "NOT CERTIFIED (estimate): every condition holds at the sampled states and where their local search led, which proves nothing elsewhere".to_string(),
    };
    let _ = writeln!(
        s,
        "continuous-time conditions (primary reading: (22) factor 4, (23) with 1/4): {word}"
    );
    s
}

/// Prints the table; the verdict.
fn check(a: &CheckArgs) -> anyhow::Result<Verdict> {
    let n = a.source.joints()?;
    ofpid_setup::dispatch_joints!(n, check_joints(a), bad_joints(n))
}

/// A joint count outside 1..=12 (refused earlier by the configuration; kept as an error).
fn bad_joints<T>(n: usize) -> anyhow::Result<T> {
    bail!("{n} joints: `ofpid gains` takes 1 to 12")
}

fn check_joints<const N: usize>(a: &CheckArgs) -> anyhow::Result<Verdict> {
    let setup = a.source.load::<N>()?;
    let cfg = setup.config();
    // the simulated runs at the end: refused before anything is computed if too long
    let d = setup.simulation().duration;
    ofpid_gains::limits::check_study(
        "duration",
        d,
        a.starts + 1,
        setup.simulation(),
        d,
        cfg.controller.sample_period,
    )?;
    let plant = setup.plant();
    let sampling = a.sampling.sampling(a.points);
    ofpid_gains::limits::check_sampling::<N>(&sampling)?;
    let spinner = spinner("checking: bounds of M and C over the torus, (23)/(24) over dq");
    let r = bounds::check_plant(plant, &cfg.controller, sampling, a.grid.spec());
    spinner.finish_and_clear();
    let (b, c) = r.map_err(|e| anyhow::anyhow!("[controller] {e}"))?;
    let k = &cfg.controller;
    let d = |v: &Vector<N>| list(v.as_slice(), None);
    println!(
        "ofpid gains check: Kp = diag({}), Ki = diag({}), Kd = diag({}), A = diag({}), B = diag({}), lambda = {}",
        d(&k.kp), d(&k.ki), d(&k.kd), d(&k.a), d(&k.b), k.lambda
    );
    print!("{}", fmt_bounds(&b, plant));
    let gravity = GravityEval::for_joints::<N>(a.grid.spec(), &sampling);
    if let GravityEval::Sampled { samples, seed, .. } = gravity {
        // the torus figures behind the box and the tail of (23)/(24), and where U is lowest
        let g = ofpid_gains::gravity_stats_for(&bounds::PlantGravity(plant), &k.setpoint, &gravity);
        println!(
            "gravity over the torus (sampled estimate, NOT a certificate: {samples} random states, seed {seed}, plus 5 %): spread of G = [{}] N m, U(q_d) - min U = {:.5} J, lowest U found at q = [{}] rad",
            list(g.spread.as_slice(), Some(3)),
            g.u_drop,
            list(g.u_min_at.as_slice(), Some(3))
        );
    }
    print!("{}", table(&c, k, &b.basis, &gravity));
    if cfg.plant.coulomb {
        println!("note: the proof leaves out the Coulomb friction of [plant]; the conditions are for the robot without it");
    }
    if k.torque_limit.is_some() || cfg.actuator.torque_limit.is_some() {
        println!("note: the proof assumes no torque clamping; the configured torque limit is not covered");
    }
    if !b.basis.is_certificate() {
        println!(
            "note: {N} joints at --points {p} would be {p}^{N} states, too many for a grid over the torus: the bounds of M and C are the worst of random states, an estimate (more --samples tighten it)",
            p = a.points
        );
    }
    if !gravity.basis().is_certificate() {
        println!(
            "note: for {N} joints (23)/(24) are evaluated at random states, not on a grid: an estimate"
        );
    }
    if c.evidence == Evidence::Estimate {
        println!(
            "note: an estimate is not a certificate: the verdict is NO or NOT CERTIFIED, never YES"
        );
    }
    // the loop as it runs: sampled at T, torque held, the bus's delay, the torque limits
    let analysis = sampled::analysis(&setup, k)?;
    print!("{}", sampled::fmt_analysis(&analysis));
    let runs = sampled::runs(&setup, k, a.starts, a.sampling.seed)?;
    print!(
        "{}",
        sampled::fmt_runs(&runs, setup.simulation().duration, a.sampling.seed)
    );
    let diverged = runs.iter().any(|r| r.diverged());
    let verdict = match Verdict::of(&c) {
        _ if !analysis.stable() || diverged => Verdict::Fails,
        v => v,
    };
    let why = match (analysis.stable(), diverged) {
        (false, _) => format!(
            " (the sampled-data loop is unstable at T = {} s; largest stable T {})",
            k.sample_period,
            sampled::period(&analysis.largest_period())
        ),
        (true, true) => " (a simulated run diverges)".to_string(),
        _ => String::new(),
    };
    let word = match verdict {
        Verdict::Certified => "YES: the continuous-time conditions hold on certified bounds, and the loop sampled at T is locally stable".to_string(),
        Verdict::Estimate => "NOT CERTIFIED (estimate)".to_string(),
        Verdict::Fails => format!("NO{why}"),
    };
    println!(
        "note: the paper's conditions (20)-(24) are for the continuous-time loop; the sampled-data figures above are local (linearised), the simulations are evidence, not proof"
    );
    println!("certified at T = {} s: {word}", k.sample_period);
    Ok(verdict)
}

fn binding(b: &Binding) -> String {
    match b {
        Binding::Condition(c) => format!("condition {c}"),
        Binding::Wish(w) => format!("wish: {w}"),
        Binding::TorqueLimit => "torque limit".to_string(),
    }
}

/// The designed configuration as commented TOML; `basis` is what the robot bounds rest on.
fn design_toml<const N: usize>(
    base: &Config<N>,
    chosen: &Candidate<N>,
    basis: &Basis,
    limit: Option<Vector<N>>,
) -> String {
    let d = &chosen.design;
    let c = &d.config;
    let mut out = String::new();
    let qd = list(c.setpoint.as_slice(), Some(4));
    let robot = if base.plant.urdf.is_some() {
        "the URDF robot of"
    } else {
        "the arm of"
    };
    if d.conditions.evidence == Evidence::Estimate {
        let _ = writeln!(
            out,
            "# ofpid gains design: NOT CERTIFIED (estimate): these gains meet conditions (20)-(24) (primary reading)"
        );
        let _ = writeln!(
            out,
            "# at every sampled state only ({}), for {robot} [plant] and q_d = [{qd}] rad;",
            basis.label()
        );
        let _ = writeln!(
            out,
            "# that proves nothing between the samples. The proof assumes no Coulomb friction and no clamping."
        );
    } else {
        let _ = writeln!(
            out,
            "# ofpid gains design: certified by conditions (20)-(24) (primary reading) for {robot}"
        );
        let _ = writeln!(
            out,
            "# [plant] and q_d = [{qd}] rad; the proof assumes no Coulomb friction and no clamping."
        );
    }
    let _ = writeln!(
        out,
        "# lambda = {:.5} is set by (20) ({} x the largest allowed, min d_i / c0 = {:.5}).",
        c.lambda,
        c.lambda / d.conditions.lambda_max,
        d.conditions.lambda_max
    );
    let s0 = c.delta.powf(c.alpha - 1.0);
    let _ = writeln!(
        out,
        "# Plainly: (20) forces a tiny lambda, so the integral removes the gravity offset G(q_d)/(Kp+Ki) with a time"
    );
    let _ = writeln!(
        out,
        "# constant of at least 1/(lambda s'(0)) = {:.1} s; settling fast needs Kp + Ki near |G(q_d)|/0.01 rad instead,",
        1.0 / (c.lambda * s0)
    );
    let _ = writeln!(
        out,
        "# with the peak torque below. `ofpid gains tradeoff` tabulates the choice."
    );
    for j in 0..N {
        let _ = writeln!(
            out,
            "# joint {}: Kp = {:.2} set by {}; Kp + Ki = {:.2} set by {}; integral time ~ {:.1} s; peak torque ~ {:.0} N m",
            j + 1,
            c.kp[j],
            binding(&d.kp_by[j]),
            c.kp[j] + c.ki[j],
            binding(&d.stiffness_by[j]),
            d.integral_time[j],
            d.peak_torque_estimate[j]
        );
    }
    let settle: Vec<String> = d
        .settle_estimate
        .iter()
        .map(|t| format!("{t:.2} s"))
        .collect();
    let _ = writeln!(
        out,
        "# estimated settling to 0.01 rad: {}",
        settle.join(", ")
    );
    let a = &chosen.analysis;
    let p = a.worst();
    let _ = writeln!(
        out,
        "# Sampled at T = {} s as it runs (local, linearised at q_d and frozen along the move): stable, spectral radius",
        c.sample_period
    );
    let _ = writeln!(
        out,
        "# {:.8} at worst; the largest stable T is {}.",
        p.radius,
        sampled::period(&a.largest_period())
    );
    if let Some(r) = &chosen.run {
        let what = match &r.outcome {
            ofpid_gains::sampled::RunOutcome::Settled { at } => {
                format!("settles to 0.01 rad in {at:.2} s")
            }
            ofpid_gains::sampled::RunOutcome::Unsettled { final_error } => format!(
                "stays bounded, {final_error:.4} rad from q_d at the end of the {} s run",
                r.samples as f64 * c.sample_period
            ),
            _ => "diverges".to_string(),
        };
        let _ = writeln!(
            out,
            "# simulated nominal move on [plant] as configured, at T{}: {what}, peak torque {} N m",
            if limit.is_some() {
                " with the torque limits on"
            } else {
                ""
            },
            list(r.peak_torque.as_slice(), Some(0))
        );
    }
    if limit.is_some() {
        let _ = writeln!(
            out,
            "# [controller] torque_limit: the loop's limits, never reached on that move (the proof assumes no clamping)."
        );
    }
    for row in d.conditions.rows() {
        let _ = writeln!(
            out,
            "#   {:<14} {:>11.5} vs {:>11.5}  {}",
            row.name,
            row.lhs,
            row.rhs,
            // design grids both or samples both (91 points: a grid for one or two joints only)
            verdict(row, row_samples(row, basis, basis))
        );
    }
    if let Some(u) = base.plant.urdf.as_ref().filter(|u| u.is_relative()) {
        let _ = writeln!(
            out,
            "# [plant] urdf = {:?} is read from the folder of the file this is saved in.",
            u.display().to_string()
        );
    }
    let mut cfg = base.clone();
    cfg.controller = *c;
    // T, the torque limits and every other setting of the input are kept
    cfg.controller.torque_limit = limit;
    let est = d.settle_estimate.max();
    if est.is_finite() {
        cfg.simulation.duration = cfg.simulation.duration.max((3.0 * est).ceil());
    }
    out.push_str(&cfg.to_toml());
    out
}

fn wishes_of<const N: usize>(base: &Config<N>) -> Wishes<N> {
    let c = &base.controller;
    let mut w = Wishes::new(c.setpoint, Vector::<N>::repeat(1.0));
    w.sample_period = c.sample_period;
    w.initial_q = base.simulation.initial_q;
    w.saturation = (c.alpha, c.beta, c.delta);
    w
}

/// A spinner on stderr (drawn only when it is a terminal) while a long computation runs.
fn spinner(message: &'static str) -> ProgressBar {
    let s = ProgressBar::new_spinner();
    s.set_message(message);
    s.enable_steady_tick(std::time::Duration::from_millis(120));
    s
}

/// The sentence of a `--settle` target that the search did not meet: the target, the best
/// design found and why.
fn settle_missed<const N: usize>(
    target: f64,
    r: &bounds::SettlingDesign<N>,
    coulomb: bool,
) -> String {
    let c = &r.design.config;
    let k = list((c.kp + c.ki).as_slice(), Some(0));
    let tried = format!(
        "{} design{}",
        r.iterations,
        if r.iterations == 1 { "" } else { "s" }
    );
    let best = match (&r.diverged, r.settle) {
        (Some(e), _) => format!(
            "the gains designed for it (Kp + Ki = [{k}] N m/rad) diverge in simulation at T = {} s: {e}",
            c.sample_period
        ),
        (None, Some(t)) => format!(
            "the best of {tried} (Kp + Ki = [{k}] N m/rad) settles to 0.01 rad in {t:.2} s in simulation"
        ),
        (None, None) => format!(
            "none of {tried} settles to 0.01 rad within the simulated {:.1} s (the last: Kp + Ki = [{k}] N m/rad)",
            r.simulated
        ),
    };
    let why = if r.diverged.is_some() {
        "; ask for a longer --settle (or a shorter sampling period)"
    } else if r.design.stiffness_by.contains(&Binding::TorqueLimit) {
        "; the torque limit caps the stiffness (see `ofpid gains tradeoff`)"
    } else if coulomb {
        "; the robot has Coulomb friction, which the designer's estimate leaves out \
(--no-coulomb for the model of the proof, or ask for a longer --settle)"
    } else {
        ""
    };
    format!("--settle {target} s cannot be met: {best}{why}. No configuration is printed (`--stiffness` designs for a given stiffness).")
}

fn design(a: &DesignArgs) -> anyhow::Result<ExitCode> {
    let n = a.source.joints()?;
    ofpid_setup::dispatch_joints!(n, design_joints(a), bad_joints(n))
}

fn design_joints<const N: usize>(a: &DesignArgs) -> anyhow::Result<ExitCode> {
    let setup = a.source.load::<N>()?;
    let base = setup.config();
    let plant = setup.plant();
    let mut w = wishes_of(base);
    let wished_limit = match &a.torque_limit {
        Some(t) => Some(t.joints::<N>("--torque-limit")?),
        None => None,
    };
    w.damping_ratio = a.damping;
    w.lambda_fraction = a.lambda_fraction;
    let sampling = a.sampling.sampling(91);
    ofpid_gains::limits::check_sampling::<N>(&sampling)?;
    let basis = sampling.basis::<N>();
    // the loop runs with the tighter of the configured and the wished torque limits
    let limit = ofpid_gains::sampled::tighter_limit(
        sampled::torque_limit(&setup, &base.controller),
        wished_limit,
    );
    // the designer caps the stiffness by the move's first torque against these too
    w.torque_limit = limit;
    // a settling target: the estimate tightened by simulating the nominal move, as far as
    // it goes; the period search below starts from that design
    let mut settled: Option<Design<N>> = None;
    match a.settle {
        Some(settle) => {
            let spinner = spinner("designing: grid search for Kp, simulating the nominal move");
            let r = bounds::design_for_settling(plant, &w, settle, &base.simulation, sampling);
            spinner.finish_and_clear();
            let r = r.context("design")?;
            if !r.met {
                eprintln!("error: {}", settle_missed(settle, &r, base.plant.coulomb));
                return Ok(ExitCode::FAILURE);
            }
            w.settle = Some(settle);
            settled = Some(r.design);
        }
        None => {
            w.stiffness = Some(match &a.stiffness {
                Some(k) => k.joints::<N>("--stiffness")?,
                None => Vector::<N>::repeat(155.0),
            });
        }
    }
    let deployment = Deployment {
        torque_limit: limit,
        period_margin: a.period_margin,
        settle: a.settle,
    };
    let progress = if std::io::stderr().is_terminal() {
        let bar = ProgressBar::new(period::MAX_CANDIDATES as u64);
        bar.set_style(
            ProgressStyle::with_template(
                "designing for T: candidate {pos}/{len} {wide_bar} {elapsed}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        bar
    } else {
        ProgressBar::hidden()
    };
    let b = bounds::sampled_bounds(plant, sampling);
    let g = bounds::PlantGravity(plant);
    let mut settings = *setup.simulation();
    if let Some(t) = a.settle {
        settings.duration = settings.duration.max(3.0 * t);
    }
    let duration = settings.duration;
    // bounded work: at most one simulated move per candidate, refused up front
    ofpid_gains::limits::check_study(
        "duration",
        duration,
        period::MAX_CANDIDATES,
        &settings,
        duration,
        base.controller.sample_period,
    )?;
    let start = setup.simulation().initial_q;
    let delay = setup.actuator().delay_samples;
    let (damping, order) = (w.damping_ratio, w.kp_order);
    let mut design_one = |w: &Wishes<N>| -> Result<Design<N>, ofpid_gains::DesignError> {
        let mut w = *w;
        w.joint_inertia = b.joint_inertia;
        w.sampling = sampling;
        match &settled {
            // the design that met the settling target, as it is
            Some(d) if w.damping_ratio == damping && w.kp_order == order => Ok(*d),
            // softened: its stiffness, another damping or Kp order
            Some(d) => {
                w.settle = None;
                w.stiffness = Some(d.config.kp + d.config.ki);
                ofpid_gains::design(&b.bounds, &g, &w)
            }
            None => ofpid_gains::design(&b.bounds, &g, &w),
        }
    };
    let mut analyse =
        |c: &RegulatorConfig<N>| ofpid_gains::sampled::analyse(plant, c, &start, delay, limit);
    let mut simulate = |c: &RegulatorConfig<N>| match sampled::runs_for(&setup, c, 0, 1, duration) {
        Ok(mut r) => r.remove(0),
        Err(e) => ofpid_gains::sampled::SimulatedRun {
            start,
            outcome: ofpid_gains::sampled::RunOutcome::Failed {
                reason: format!("{e:#}"),
            },
            peak_torque: Vector::zeros(),
            clamped_samples: 0,
            samples: 0,
        },
    };
    let result = period::design_for_period(
        &w,
        &deployment,
        &mut design_one,
        &mut analyse,
        &mut simulate,
        &mut |i, _| progress.set_position(i as u64),
    );
    progress.finish_and_clear();
    let chosen = match result {
        Ok(pd) => pd.chosen,
        Err(PeriodDesignError::Missed {
            missed,
            best,
            tried,
        }) => {
            let mut msg = format!(
                "cannot meet {} at T = {} s ({tried} candidate designs tried)",
                missed.words(),
                base.controller.sample_period
            );
            if let Some(c) = best.as_ref() {
                let _ = write!(msg, "; the best found:\n{}", candidate_words(c, limit));
            }
            bail!(msg);
        }
        Err(e) => return Err(anyhow::Error::new(e).context("design")),
    };
    // a URDF named relative to the input file must still load from where the output goes
    let mut written = base.clone();
    if let (Some(out), Some(u)) = (&a.out, base.plant.urdf.as_ref().filter(|u| u.is_relative())) {
        let input_dir = a
            .source
            .source
            .config
            .as_deref()
            .and_then(Path::parent)
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
        let out_dir = out.parent().filter(|p| !p.as_os_str().is_empty());
        let same = |a: &Path, b: &Path| match (a.canonicalize(), b.canonicalize()) {
            (Ok(a), Ok(b)) => a == b,
            _ => false,
        };
        if !same(&input_dir, out_dir.unwrap_or(Path::new("."))) {
            let full = input_dir.join(u);
            written.plant.urdf = Some(full.canonicalize().unwrap_or(full));
        }
    }
    let text = design_toml(&written, &chosen, &basis, limit);
    match &a.out {
        Some(p) => {
            let mut o = crate::output::Output::create(&crate::output::Target::File(p.clone()))?;
            if let Err(e) = o.writer().write_all(text.as_bytes()) {
                return Err(o.write_error(&e));
            }
            o.commit()?;
            eprintln!("ofpid gains design: wrote {}", p.display());
        }
        None => print!("{text}"),
    }
    Ok(if chosen.design.conditions.evidence == Evidence::Estimate {
        eprintln!(
            "note: NOT CERTIFIED (estimate): {N} joints are too many for a grid over the torus; the gains meet the conditions at every sampled state ({}), which is no proof (exit status 3)",
            basis.label()
        );
        ExitCode::from(ESTIMATE_EXIT)
    } else {
        ExitCode::SUCCESS
    })
}

/// A candidate of the period design in words (for the message when none passes).
fn candidate_words<const N: usize>(c: &Candidate<N>, limit: Option<Vector<N>>) -> String {
    let k = &c.design.config;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "  Kp = [{}], Ki = [{}], Kd = [{}], A = B = [{}], lambda = {} (stiffness x {}, damping ratio x {})",
        list(k.kp.as_slice(), Some(3)),
        list(k.ki.as_slice(), Some(3)),
        list(k.kd.as_slice(), Some(3)),
        list(k.a.as_slice(), Some(1)),
        k.lambda,
        c.softening.0,
        c.softening.1
    );
    s.push_str(&sampled::fmt_analysis(&c.analysis));
    if let Some(r) = &c.run {
        s.push_str(&sampled::fmt_runs(std::slice::from_ref(r), f64::NAN, 0));
    }
    if let Some(l) = limit {
        let _ = writeln!(s, "  torque limits [{}] N m", list(l.as_slice(), Some(1)));
    }
    s.trim_end().to_string()
}

/// What a Monte Carlo study runs, as its JSON-lines parts record it: two parts merge only if
/// this, the joint count and the [`MonteCarloSpec`] are equal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct McStudy<const N: usize> {
    /// `--gains`: designed, paper, paper-kp150 or config.
    gains: String,
    /// `--settle` of the designed gains [s]; `null` for the others.
    settle: Option<f64>,
    /// For designed gains on sampled bounds (three joints or more): what the bounds rest on
    /// ([`Basis::label`]), so that every report says NOT CERTIFIED (estimate); else `null`.
    estimate: Option<String>,
    /// The gains and setpoint run.
    controller: RegulatorConfig<N>,
    /// The robot.
    robot: McRobot,
}

/// The robot of a study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
enum McRobot {
    /// The paper's two-link arm: its parameters (Table I and `coulomb`).
    Arm(ArmParams),
    /// A URDF chain, known by its dynamics wherever its file lies.
    Urdf {
        /// [`shards::plant_fingerprint`] of the robot as configured.
        fingerprint: String,
        /// Whether it has Coulomb friction on some joint.
        coulomb: bool,
    },
}

impl McRobot {
    fn of<const N: usize>(plant: &RobotPlant<N>) -> Self {
        match plant.arm_params() {
            Some(p) => McRobot::Arm(p),
            None => {
                let c = plant.coulomb_friction();
                McRobot::Urdf {
                    fingerprint: shards::plant_fingerprint(plant),
                    coulomb: c
                        .positive
                        .iter()
                        .chain(c.negative.iter())
                        .any(|x| *x != 0.0),
                }
            }
        }
    }

    fn coulomb(&self) -> bool {
        match self {
            McRobot::Arm(p) => p.coulomb,
            McRobot::Urdf { coulomb, .. } => *coulomb,
        }
    }
}

/// `[a, b, ...]` with `prec` decimals.
fn bracket(v: &[f64], prec: usize) -> String {
    format!("[{}]", list(v, Some(prec)))
}

/// The first lines of the report: the gains and the settings.
fn mc_header<const N: usize>(study: &McStudy<N>, spec: &MonteCarloSpec) -> String {
    let k = &study.controller;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "ofpid gains montecarlo: {} gains Kp = {}, Ki = {}, Kd = {}, A = {}, B = {}, lambda = {:.5}",
        study.gains,
        bracket(k.kp.as_slice(), 3),
        bracket(k.ki.as_slice(), 3),
        bracket(k.kd.as_slice(), 3),
        bracket(k.a.as_slice(), 2),
        bracket(k.b.as_slice(), 2),
        k.lambda
    );
    let robot = match study.robot {
        McRobot::Arm(_) => String::new(),
        McRobot::Urdf { .. } => format!(", URDF robot of {N} joint{}", plural(N)),
    };
    let _ = writeln!(
        s,
        "  {} runs, q0 uniform on [-pi, pi)^{N}, q0' uniform on [-{m}, {m}]^{N} rad/s, seed {}, horizon {} s, substep {} s, q_d = {} rad, Coulomb friction {}{robot}",
        spec.runs,
        spec.seed,
        spec.horizon,
        spec.substep,
        bracket(k.setpoint.as_slice(), 4),
        if study.robot.coulomb() { "on" } else { "off" },
        m = spec.max_speed
    );
    if let Some(label) = &study.estimate {
        let _ = writeln!(s, "{}", estimate_note(label));
    }
    if study.robot.coulomb() {
        let _ = writeln!(
            s,
            "note: the proof leaves out Coulomb friction; with it a joint can stick short of q_d (--no-coulomb for the proof's model)"
        );
    }
    s
}

/// The label of gains designed on sampled bounds.
fn estimate_note(label: &str) -> String {
    format!(
        "note: NOT CERTIFIED (estimate): the designed gains rest on sampled bounds ({label}): they meet (20)-(24) at the sampled states only, which proves nothing between them"
    )
}

fn plural(n: usize) -> &'static str {
    if n == 1 {
        ""
    } else {
        "s"
    }
}

/// The summary of a whole study: the same for one run and for merged parts.
fn mc_summary<const N: usize>(study: &McStudy<N>, mc: &MonteCarlo<N>) -> String {
    let spec = &mc.spec;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "montecarlo: runs={} converged={} tol={} horizon={} peak_torque={:.1}",
        spec.runs, mc.converged, spec.tol, spec.horizon, mc.peak_torque
    );
    if let Some(r) = mc.slowest_run() {
        let s0 = &r.result;
        let _ = writeln!(
            s,
            "slowest converged: run {}, settles to {} rad at t = {:.2} s from q0 = {} rad, q0' = {} rad/s",
            r.index,
            spec.tol,
            s0.settle.unwrap_or(f64::NAN),
            bracket(s0.initial.q.as_slice(), 3),
            bracket(s0.initial.dq.as_slice(), 3)
        );
    }
    for r in mc.failures().take(10) {
        let x = &r.result;
        if x.final_error.is_infinite() {
            let _ = writeln!(
                s,
                "not converged: run {}, q0 = [{:.3}, {:.3}] rad, q0' = [{:.3}, {:.3}] rad/s, diverged: stopped at t = {:.3} s ([simulation] error_bound or max_steps)",
                r.index, x.initial.q[0], x.initial.q[1], x.initial.dq[0], x.initial.dq[1], x.stopped_at
            );
            continue;
        }
        let _ = writeln!(
            s,
            "not converged: run {}, q0 = {} rad, q0' = {} rad/s, |dq| = {:.4} rad at t = {:.1} s",
            r.index,
            bracket(x.initial.q.as_slice(), 3),
            bracket(x.initial.dq.as_slice(), 3),
            x.final_error,
            x.stopped_at
        );
    }
    if study.estimate.is_some() {
        let _ = writeln!(
            s,
            "gains: NOT CERTIFIED (estimate): designed on sampled bounds; the runs above are evidence, not a certificate"
        );
    }
    s
}

fn require_all<const N: usize>(mc: &MonteCarlo<N>) -> anyhow::Result<()> {
    let spec = &mc.spec;
    if !mc.all_converged() {
        bail!(
            "{} of {} runs did not converge to {} rad within {} s",
            spec.runs - mc.converged,
            spec.runs,
            spec.tol,
            spec.horizon
        );
    }
    Ok(())
}

/// Writes a part to `path` (`-`: stdout).
fn write_jsonl<const N: usize>(
    path: &Path,
    study: &McStudy<N>,
    spec: &MonteCarloSpec,
    shard: Shard,
    runs: &[studies::MonteCarloRun<N>],
) -> anyhow::Result<()> {
    let r = if path == Path::new("-") {
        shards::write_part(std::io::stdout().lock(), study, spec, shard, runs)
    } else {
        let file = std::fs::File::create(path)
            .with_context(|| format!("{}: cannot create", path.display()))?;
        shards::write_part(std::io::BufWriter::new(file), study, spec, shard, runs)
    };
    r.with_context(|| format!("{}: cannot write", path.display()))
}

/// Prints the report to stdout, or to stderr when the JSON lines go to stdout.
fn report(to_stderr: bool, text: &str) {
    if to_stderr {
        eprint!("{text}");
    } else {
        print!("{text}");
        let _ = std::io::stdout().flush();
    }
}

/// The paper's gains (two joints) as the regulator of the `N`-joint robot, with the
/// configuration's setpoint; refused unless the robot is the paper's two-link arm.
fn paper_gains<const N: usize>(
    gains: McGains,
    paper: RegulatorConfig<2>,
    base: &Config<N>,
    plant: &RobotPlant<N>,
) -> anyhow::Result<RegulatorConfig<N>> {
    let robot = match plant.arm_params() {
        Some(_) => None,
        None => Some(format!("a URDF robot of {N} joint{}", plural(N))),
    };
    let refused = |robot: String| {
        anyhow::anyhow!(
            "--gains {}: the paper's gains are for its two-link arm; this configuration is {robot}: use `--gains config` (the configuration's [controller]) or `--gains designed`",
            gains.name()
        )
    };
    if let Some(r) = robot {
        return Err(refused(r));
    }
    // N is 2 here (the arm is only built with two joints): the same values, as RegulatorConfig<N>
    let value = serde_json::to_value(paper).context("paper gains")?;
    let mut c: RegulatorConfig<N> =
        serde_json::from_value(value).map_err(|_| refused(format!("of {N} joint{}", plural(N))))?;
    c.setpoint = base.controller.setpoint;
    Ok(c)
}

fn montecarlo(a: &MonteCarloArgs) -> anyhow::Result<()> {
    let n = a.source.joints()?;
    ofpid_setup::dispatch_joints!(n, montecarlo_joints(a), bad_joints(n))
}

fn montecarlo_joints<const N: usize>(a: &MonteCarloArgs) -> anyhow::Result<()> {
    let setup = a.source.load::<N>()?;
    let base = setup.config();
    let plant = setup.plant();
    // the sizes first, before the design and the runs: the substep within T and above
    // T / max_steps, the work of this process's runs within the cap (the runs use the
    // default [simulation] error_bound and max_steps: `studies::convergence_run`)
    let fixed = ofpid_plant::SimSettings::<N>::default().fixed_rk4(a.substep);
    let period = base.controller.sample_period;
    fixed
        .check_period(period)
        .map_err(|e| Refused(format!("--substep {}: {}", a.substep, e.reason)))?;
    let shard = a.shard.unwrap_or(Shard::WHOLE);
    let indices = shard.indices(a.runs);
    ofpid_gains::limits::check_study(
        "horizon",
        a.horizon,
        indices.len(),
        &fixed,
        a.horizon,
        period,
    )?;
    let mut estimate = None;
    let cfg = match a.gains {
        McGains::Paper => paper_gains(a.gains, RegulatorConfig::paper(), base, plant)?,
        McGains::PaperKp150 => paper_gains(a.gains, RegulatorConfig::paper_kp150(), base, plant)?,
        McGains::Config => base.controller,
        McGains::Designed => {
            let w = wishes_of(base);
            let sampling = Sampling::new(91);
            let r = bounds::design_for_settling(plant, &w, a.settle, &base.simulation, sampling)
                .context("design")?;
            if r.design.conditions.evidence == Evidence::Estimate {
                estimate = Some(sampling.basis::<N>().label());
            }
            r.design.config
        }
    };
    let study = McStudy {
        gains: a.gains.name(),
        settle: (a.gains == McGains::Designed).then_some(a.settle),
        estimate,
        controller: cfg,
        robot: McRobot::of(plant),
    };
    let spec = MonteCarloSpec {
        runs: a.runs,
        seed: a.seed,
        max_speed: a.max_speed,
        horizon: a.horizon,
        substep: a.substep,
        tol: a.tol,
    };
    let to_stderr = a.jsonl.as_deref() == Some(Path::new("-"));
    report(to_stderr, &mc_header(&study, &spec));
    let bar = ProgressBar::new(indices.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} runs, {elapsed} elapsed, eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let runs = studies::monte_carlo_runs(&cfg, plant, &spec, indices, &|| bar.inc(1));
    bar.finish_and_clear();
    let runs = runs.map_err(|e| anyhow::anyhow!("{e}"))?;
    if let Some(path) = &a.jsonl {
        write_jsonl(path, &study, &spec, shard, &runs)?;
    }
    if a.shard.is_some() {
        let converged = runs.iter().filter(|r| r.result.converged).count();
        report(
            to_stderr,
            &format!(
                "montecarlo shard {shard}: runs={} converged={converged} of the study's {} runs; wrote {}: combine the parts with `ofpid gains merge`\n",
                runs.len(),
                a.runs,
                a.jsonl.as_deref().unwrap_or(Path::new("-")).display()
            ),
        );
        if a.require_all && converged < runs.len() {
            bail!(
                "{} of {} runs of shard {shard} did not converge to {} rad within {} s",
                runs.len() - converged,
                runs.len(),
                a.tol,
                a.horizon
            );
        }
        return Ok(());
    }
    let mc = MonteCarlo::from_runs(spec, runs);
    report(to_stderr, &mc_summary(&study, &mc));
    if a.require_all {
        require_all(&mc)?;
    }
    Ok(())
}

/// A part to read: its name and its lines.
type PartInput = (String, Box<dyn std::io::BufRead>);

fn open_part(path: &Path) -> anyhow::Result<PartInput> {
    let name = path.display().to_string();
    let input: Box<dyn std::io::BufRead> = if path == Path::new("-") {
        Box::new(std::io::stdin().lock())
    } else {
        let file = std::fs::File::open(path).with_context(|| format!("{name}: cannot open"))?;
        Box::new(BufReader::new(file))
    };
    Ok((name, input))
}

fn merge(a: &MergeArgs) -> anyhow::Result<()> {
    // the first part's study record gives the joint count every part must have
    let (name, input) = open_part(&a.parts[0])?;
    let (n, input) = shards::part_joints(&name, input)?;
    let first: PartInput = (name, Box::new(input));
    ofpid_setup::dispatch_joints!(n, merge_joints(a, first), bad_joints(n))
}

fn merge_joints<const N: usize>(a: &MergeArgs, first: PartInput) -> anyhow::Result<()> {
    let mut parts: Vec<Part<McStudy<N>, N>> = Vec::new();
    let (name, input) = first;
    parts.push(shards::read_part(&name, input)?);
    for path in &a.parts[1..] {
        let (name, input) = open_part(path)?;
        parts.push(shards::read_part(&name, input)?);
    }
    let n = parts.len();
    let (study, mc) = shards::merge(parts)?;
    let to_stderr = a.jsonl.as_deref() == Some(Path::new("-"));
    if let Some(path) = &a.jsonl {
        write_jsonl(path, &study, &mc.spec, Shard::WHOLE, &mc.runs)?;
    }
    eprintln!("merged {n} parts of {} runs", mc.spec.runs);
    report(to_stderr, &mc_header(&study, &mc.spec));
    report(to_stderr, &mc_summary(&study, &mc));
    if a.require_all {
        require_all(&mc)?;
    }
    Ok(())
}

fn tradeoff(a: &TradeoffArgs) -> anyhow::Result<()> {
    let n = a.source.joints()?;
    ofpid_setup::dispatch_joints!(n, tradeoff_joints(a), bad_joints(n))
}

/// The wished stiffness of each row: `--stiffness` (a number for every joint, or one per
/// joint), or by default joint 1 at 155 ... 3000 N m/rad and the others at the paper's 155.
fn tradeoff_rows<const N: usize>(a: &TradeoffArgs) -> anyhow::Result<Vec<Vector<N>>> {
    let Some(rows) = &a.stiffness else {
        return Ok(DEFAULT_TRADEOFF
            .iter()
            .map(|&k1| Vector::<N>::from_fn(|j, _| if j == 0 { k1 } else { 155.0 }))
            .collect());
    };
    if rows.is_empty() {
        bail!("--stiffness: want at least one stiffness");
    }
    rows.iter()
        .map(|r| match r.0.as_slice() {
            [k] => Ok(Vector::<N>::repeat(*k)),
            v if v.len() == N => Ok(Vector::<N>::from_column_slice(v)),
            v => bail!(
                "--stiffness: {} has {} values, expected {N} (one per joint, as K1:K2:...) or one for every joint",
                v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(":"),
                v.len()
            ),
        })
        .collect()
}

/// Joint 1's stiffness in the rows of `tradeoff` without `--stiffness` [N m/rad].
const DEFAULT_TRADEOFF: [f64; 7] = [155.0, 500.0, 1000.0, 1500.0, 2000.0, 2500.0, 3000.0];

fn tradeoff_joints<const N: usize>(a: &TradeoffArgs) -> anyhow::Result<()> {
    let wished = tradeoff_rows::<N>(a)?;
    let setup = a.source.load::<N>()?;
    let base = setup.config();
    let plant = setup.plant();
    let w0 = wishes_of(base);
    let mut settings = base.simulation;
    settings.duration = a.duration;
    if let Some(h) = a.substep {
        settings = settings.fixed_rk4(h);
        settings
            .check_period(base.controller.sample_period)
            .map_err(|e| Refused(format!("--substep {h}: {}", e.reason)))?;
    }
    // refused before anything runs (the library checks it too)
    ofpid_gains::limits::check_study(
        "duration",
        a.duration,
        wished.len(),
        &settings,
        a.duration,
        w0.sample_period,
    )?;
    let sampling = Sampling::new(91);
    let estimate = !sampling.basis::<N>().is_certificate();
    println!(
        "ofpid gains tradeoff: {} for q_d = {} rad from q0 = {} rad, {} s simulated on [plant] (Coulomb friction {})",
        if estimate {
            "gains designed on sampled bounds (NOT CERTIFIED (estimate))"
        } else {
            "certified gains"
        },
        bracket(w0.setpoint.as_slice(), 4),
        bracket(w0.initial_q.as_slice(), 4),
        a.duration,
        if base.plant.coulomb { "on" } else { "off" }
    );
    let bar = ProgressBar::new(wished.len() as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} {pos}/{len} rows designed and simulated, {elapsed} elapsed",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.enable_steady_tick(std::time::Duration::from_millis(120));
    let rows = studies::tradeoff(plant, &w0, &wished, &settings, 91, &|| bar.inc(1));
    bar.finish_and_clear();
    let rows = rows.context("design")?;
    let mut head: Vec<String> = Vec::new();
    let cols: [(&str, &str, usize); 5] = [
        ("K", "", 8),
        ("Kp", "", 8),
        ("peak", " Nm", 9),
        ("ts", " 10m", 8),
        ("ts", " 1m", 8),
    ];
    for (name, unit, w) in cols {
        for j in 1..=N {
            head.push(format!("{:>w$}", format!("{name}{j}{unit}")));
        }
    }
    head.push(format!("{:>5}", "cert"));
    println!("{}", head.join(" "));
    let t = |x: Option<f64>| x.map_or("never".to_string(), |t| format!("{t:.2}"));
    for r in &rows {
        let (m, c) = (&r.metrics, &r.design.config);
        let mut cells: Vec<String> = Vec::new();
        cells.extend((0..N).map(|j| format!("{:>8.0}", c.kp[j] + c.ki[j])));
        cells.extend((0..N).map(|j| format!("{:>8.1}", c.kp[j])));
        cells.extend((0..N).map(|j| format!("{:>9.0}", m.peak_torque[j])));
        cells.extend((0..N).map(|j| format!("{:>8}", t(m.settling_10mrad[j]))));
        cells.extend((0..N).map(|j| format!("{:>8}", t(m.settling_1mrad[j]))));
        let cert = match Verdict::of(&r.design.conditions) {
            Verdict::Certified => "yes",
            Verdict::Estimate => "est",
            Verdict::Fails => "NO",
        };
        cells.push(format!("{cert:>5}"));
        println!("{}", cells.join(" "));
    }
    println!("(K = Kp + Ki in N m/rad; ts = settling time in s to 0.01 / 0.001 rad; lambda is fixed by (20))");
    if estimate {
        println!(
            "(est: NOT CERTIFIED (estimate): {N} joints are too many for a grid over the torus; each row meets (20)-(24) at the sampled states only ({}), which proves nothing between them)",
            sampling.basis::<N>().label()
        );
    }
    Ok(())
}

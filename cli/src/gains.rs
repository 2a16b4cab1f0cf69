//! `ofpid gains`: the paper's stability conditions (20)-(24) for a robot and its gains.
//!
//! * `ofpid gains check [--preset paper | --config FILE]`: a table of every condition with
//!   its two sides, its margin and the verdict (both OCR readings of (22) and (23)).
//! * `ofpid gains design [--config FILE] [--settle S | --stiffness K1,K2]`: certified gains,
//!   printed as a complete TOML configuration that `ofpid simulate --config` accepts.
//! * `ofpid gains montecarlo`: many random initial states (positions on the whole circle,
//!   velocities up to 10 rad/s) on the arm without Coulomb friction, on both cores.
//!
//! The conditions are those of the continuous-time proof: no Coulomb friction, no torque
//! clamping. See `docs/gains.md` for the finding on the paper's own example.
//!
//! All the computing is in `ofpid-gains`; this module parses, calls it and prints.
//! Exit status of `check`: 0 certified, 1 not certified (the table is still printed), 2 error.
//! `design` exits 0 only with certified gains, else 1 with the reason.

use crate::preset::Preset;
use anyhow::{bail, Context};
use clap::{Args, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use ofpid_core::{RegulatorConfig, Vector};
use ofpid_gains::{
    bounds, studies, Binding, Condition, Conditions, Design, GridSpec, MonteCarloSpec,
    SampledBounds, Wishes,
};
use ofpid_plant::{ArmParams, TwoLinkArm};
use ofpid_setup::{Config, Setup};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `ofpid gains`.
#[derive(Debug, Args)]
pub struct GainsArgs {
    #[command(subcommand)]
    command: GainsCommand,
}

#[derive(Debug, Subcommand)]
enum GainsCommand {
    /// Print a table of conditions (20)-(24) for the gains and the arm of a preset or file.
    #[command(after_help = CHECK_EXIT)]
    Check(CheckArgs),
    /// Propose gains that satisfy (20)-(24); prints a TOML configuration for `simulate`.
    #[command(after_help = DESIGN_EXIT)]
    Design(DesignArgs),
    /// Random initial states on the arm without Coulomb friction: do they all converge?
    Montecarlo(MonteCarloArgs),
    /// Certified gains for a range of stiffnesses: simulated settling time against peak torque.
    Tradeoff(TradeoffArgs),
}

/// `ofpid gains check --help`: the exit statuses, like `cmp` and `diff`.
const CHECK_EXIT: &str =
    "Exit status: 0 if the gains are certified (YES), 1 if they are not (NO; the table \
is still printed), 2 on an error (bad configuration, unreadable file).";

/// `ofpid gains design --help`: the exit statuses.
const DESIGN_EXIT: &str = "Exit status: 0 with certified gains; 1 if no certified gains can be designed \
(the reason is printed, e.g. a joint without viscous damping, for which condition (20) never holds) \
or on any other error.";

/// Where the gains and the arm come from.
#[derive(Debug, Args, Clone)]
struct Source {
    /// Built-in configuration [default: paper].
    #[arg(long, value_enum, conflicts_with = "config")]
    preset: Option<Preset>,
    /// Configuration file (the format of `ofpid preset paper`).
    #[arg(long, value_name = "FILE.toml")]
    config: Option<PathBuf>,
}

impl Source {
    fn load(&self) -> anyhow::Result<Config> {
        match &self.config {
            Some(path) => Ok(Setup::load(path)?.config().clone()),
            None => Ok(self.preset.unwrap_or_default().config()),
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
    /// Grid points per joint over [0, 2 pi) for the bounds of M and C.
    #[arg(long, default_value_t = 181)]
    points: usize,
}

#[derive(Debug, Args)]
struct DesignArgs {
    /// Configuration to start from (its arm, setpoint, sampling period, start position
    /// `[simulation] initial_q` and saturation) [default: preset paper].
    #[arg(long, value_name = "FILE.toml")]
    config: Option<PathBuf>,
    /// Wanted settling time to 0.01 rad of the nominal move [s], verified by simulation.
    #[arg(long, value_name = "S", conflicts_with = "stiffness")]
    settle: Option<f64>,
    /// Wanted stiffness Kp + Ki per joint [N m/rad] [default: 155,155 as in the paper].
    #[arg(long, value_name = "K1,K2", value_parser = parse_pair)]
    stiffness: Option<[f64; 2]>,
    /// Torque limits per joint [N m]: the stiffness is capped so that the nominal move's first
    /// torque stays within them (the proof assumes no clamping, so none is configured).
    #[arg(long, value_name = "T1,T2", value_parser = parse_pair)]
    torque_limit: Option<[f64; 2]>,
    /// Damping ratio of the fast mode.
    #[arg(long, default_value_t = 1.0)]
    damping: f64,
    /// lambda as a fraction of the largest value (20) allows.
    #[arg(long, default_value_t = 0.9)]
    lambda_fraction: f64,
    /// Write the TOML to this file instead of stdout.
    #[arg(long, value_name = "FILE.toml")]
    out: Option<PathBuf>,
}

/// Which gains a Monte Carlo run uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum McGains {
    /// Designed by `ofpid gains design --settle S` (see `--settle`).
    Designed,
    /// The paper's preset (Ki = diag(150, 15)).
    Paper,
    /// The paper's other reading (Kp = diag(150, 15)).
    PaperKp150,
    /// The `[controller]` of `--config`.
    Config,
}

#[derive(Debug, Args)]
struct MonteCarloArgs {
    /// Gains to test.
    #[arg(long, value_enum, default_value_t = McGains::Designed)]
    gains: McGains,
    /// Configuration file for `--gains config` (its arm too).
    #[arg(long, value_name = "FILE.toml")]
    config: Option<PathBuf>,
    /// Settling target of the designed gains [s].
    #[arg(long, default_value_t = 3.0)]
    settle: f64,
    /// Number of random initial states.
    #[arg(long, default_value_t = 200)]
    runs: usize,
    /// Seed of the initial states.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Largest initial speed per joint [rad/s].
    #[arg(long, default_value_t = 10.0)]
    max_speed: f64,
    /// Simulated horizon per run [s].
    #[arg(long, default_value_t = 120.0)]
    horizon: f64,
    /// Fixed RK4 substep [s] (no Coulomb friction: the dynamics are smooth).
    #[arg(long, default_value_t = 1e-3)]
    substep: f64,
    /// Convergence tolerance on |q - q_d| [rad].
    #[arg(long, default_value_t = 1e-3)]
    tol: f64,
    /// Keep the arm's Coulomb friction (the proof leaves it out).
    #[arg(long)]
    coulomb: bool,
    /// Exit with an error unless every run converges.
    #[arg(long)]
    require_all: bool,
}

#[derive(Debug, Args)]
struct TradeoffArgs {
    /// Configuration to start from (arm, setpoint, start, sampling period) [default: preset paper].
    #[arg(long, value_name = "FILE.toml")]
    config: Option<PathBuf>,
    /// Joint-1 stiffnesses Kp + Ki to try [N m/rad] (joint 2 keeps 155 or what (24) forces).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "155,500,1000,1500,2000,2500,3000"
    )]
    stiffness: Vec<f64>,
    /// Simulated time per case [s].
    #[arg(long, default_value_t = 120.0)]
    duration: f64,
    /// Integrate with fixed RK4 substeps of at most this [s] (default: the configuration's
    /// integrator, adaptive unless it sets integrator = "fixed-rk4").
    #[arg(long)]
    substep: Option<f64>,
}

fn parse_pair(s: &str) -> Result<[f64; 2], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>().map_err(|e| format!("{x:?}: {e}")))
        .collect::<Result<_, _>>()?;
    match v[..] {
        [a, b] if a.is_finite() && b.is_finite() && a > 0.0 && b > 0.0 => Ok([a, b]),
        _ => Err(format!("want two positive numbers A,B, got {s:?}")),
    }
}

/// Runs `ofpid gains ...`. `check` reports its own errors and gives the exit status 0
/// (certified), 1 (not certified) or 2 (error); the other subcommands give 0 on success and
/// leave their errors to the caller.
pub fn run(args: &GainsArgs) -> anyhow::Result<ExitCode> {
    match &args.command {
        GainsCommand::Check(a) => Ok(match check(a) {
            Ok(true) => ExitCode::SUCCESS,
            Ok(false) => ExitCode::from(1),
            Err(e) => {
                eprintln!("error: {e:#}");
                ExitCode::from(2)
            }
        }),
        GainsCommand::Design(a) => design(a).map(|()| ExitCode::SUCCESS),
        GainsCommand::Montecarlo(a) => montecarlo(a).map(|()| ExitCode::SUCCESS),
        GainsCommand::Tradeoff(a) => tradeoff(a).map(|()| ExitCode::SUCCESS),
    }
}

fn arm_of(params: &ArmParams) -> anyhow::Result<TwoLinkArm> {
    TwoLinkArm::new(*params).map_err(|e| anyhow::anyhow!("[plant] {e}"))
}

fn fmt_bounds(b: &SampledBounds<2>, p: &ArmParams) -> String {
    let (lo, hi, cm) = bounds::arm_bounds_analytic(p);
    let mut s = String::new();
    let bb = &b.bounds;
    let _ = writeln!(
        s,
        "robot bounds ({}x{} grid over the torus, margins included; closed form in brackets):",
        b.points, b.points
    );
    let _ = writeln!(
        s,
        "  lambda_m(M) = {:.5} kg m^2 [{lo:.5}]   lambda_M(M) = {:.5} kg m^2 [{hi:.5}]",
        bb.mass_min, bb.mass_max
    );
    let _ = writeln!(
        s,
        "  C_M = {:.5} kg m^2 [{cm:.5}]   D = diag({}, {}) N m s",
        bb.coriolis, bb.viscous[0], bb.viscous[1]
    );
    s
}

fn verdict(c: &Condition) -> &'static str {
    if c.holds() {
        "holds"
    } else {
        "FAILS"
    }
}

/// The conditions as a text table.
fn table(c: &Conditions, cfg: &RegulatorConfig<2>) -> String {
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
    let _ = writeln!(
        s,
        "(23)/(24) for q_d = [{:.4}, {:.4}] rad over all dq (grid + analytic tail; a' and a are lower bounds up to the grid's resolution)",
        cfg.setpoint[0], cfg.setpoint[1]
    );
    let _ = writeln!(
        s,
        "{:<15} {:>12} {:>4} {:>12} {:>12} {:>7}  reading",
        "condition", "left", "", "right", "margin", "verdict"
    );
    for row in c.rows() {
        let op = if row.strict { ">" } else { ">=" };
        let where_ = match row.name {
            "(23)" | "(23) with 1/2" | "(24)" if row.lhs < row.rhs || !row.holds() => {
                format!(" worst at dq = [{:.3}, {:.3}] rad", row.at[0], row.at[1])
            }
            _ => String::new(),
        };
        let _ = writeln!(
            s,
            "{:<15} {:>12.5} {:>4} {:>12.5} {:>12.5} {:>7}  {}{}",
            row.name,
            row.lhs,
            op,
            row.rhs,
            row.margin(),
            verdict(row),
            row.what,
            where_
        );
    }
    let _ = writeln!(
        s,
        "certified (primary reading: (22) factor 4, (23) with 1/4): {}",
        if c.certified() { "YES" } else { "NO" }
    );
    s
}

/// Prints the table; `Ok(certified)`.
fn check(a: &CheckArgs) -> anyhow::Result<bool> {
    let cfg = a.source.load()?;
    let arm = arm_of(&cfg.plant)?;
    let (b, c) = bounds::check_plant(&arm, &cfg.controller, a.points, a.grid.spec())
        .map_err(|e| anyhow::anyhow!("[controller] {e}"))?;
    let k = &cfg.controller;
    println!(
        "ofpid gains check: Kp = diag({}, {}), Ki = diag({}, {}), Kd = diag({}, {}), A = diag({}, {}), B = diag({}, {}), lambda = {}",
        k.kp[0], k.kp[1], k.ki[0], k.ki[1], k.kd[0], k.kd[1], k.a[0], k.a[1], k.b[0], k.b[1], k.lambda
    );
    print!("{}", fmt_bounds(&b, &cfg.plant));
    print!("{}", table(&c, k));
    if cfg.plant.coulomb {
        println!("note: the proof leaves out the Coulomb friction of [plant]; the conditions are for the arm without it");
    }
    if k.torque_limit.is_some() || cfg.actuator.torque_limit.is_some() {
        println!("note: the proof assumes no torque clamping; the configured torque limit is not covered");
    }
    println!(
        "note: the proof is in continuous time; sampling at T = {} s is not covered",
        k.sample_period
    );
    Ok(c.certified())
}

fn binding(b: &Binding) -> String {
    match b {
        Binding::Condition(c) => format!("condition {c}"),
        Binding::Wish(w) => format!("wish: {w}"),
        Binding::TorqueLimit => "torque limit".to_string(),
    }
}

/// The designed configuration as commented TOML.
fn design_toml(base: &Config, d: &Design<2>, simulated: Option<(f64, [f64; 2])>) -> String {
    let c = &d.config;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# ofpid gains design: certified by conditions (20)-(24) (primary reading) for the arm of"
    );
    let _ = writeln!(
        out,
        "# [plant] and q_d = [{:.4}, {:.4}] rad; the proof assumes no Coulomb friction and no clamping.",
        c.setpoint[0], c.setpoint[1]
    );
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
    for j in 0..2 {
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
    let _ = writeln!(
        out,
        "# estimated settling to 0.01 rad: {:.2} s, {:.2} s",
        d.settle_estimate[0], d.settle_estimate[1]
    );
    if let Some((settle, peak)) = simulated {
        let _ = writeln!(
            out,
            "# simulated nominal move on [plant] as configured: settles to 0.01 rad in {settle:.2} s, peak torque {:.0}, {:.0} N m",
            peak[0], peak[1]
        );
    }
    for row in d.conditions.rows() {
        let _ = writeln!(
            out,
            "#   {:<14} {:>11.5} vs {:>11.5}  {}",
            row.name,
            row.lhs,
            row.rhs,
            verdict(row)
        );
    }
    let mut cfg = base.clone();
    cfg.controller = *c;
    let est = d.settle_estimate.max();
    if est.is_finite() {
        cfg.simulation.duration = cfg.simulation.duration.max((3.0 * est).ceil());
    }
    out.push_str(&cfg.to_toml());
    out
}

fn wishes_of(base: &Config) -> Wishes<2> {
    let c = &base.controller;
    let mut w = Wishes::new(c.setpoint, Vector::<2>::repeat(1.0));
    w.sample_period = c.sample_period;
    w.initial_q = base.simulation.initial_q;
    w.saturation = (c.alpha, c.beta, c.delta);
    w
}

fn design(a: &DesignArgs) -> anyhow::Result<()> {
    let base = match &a.config {
        Some(p) => Setup::load(p)?.config().clone(),
        None => Preset::Paper.config(),
    };
    let arm = arm_of(&base.plant)?;
    let mut w = wishes_of(&base);
    w.torque_limit = a.torque_limit.map(|t| Vector::<2>::new(t[0], t[1]));
    w.damping_ratio = a.damping;
    w.lambda_fraction = a.lambda_fraction;
    let text = if let Some(settle) = a.settle {
        if !(settle.is_finite() && settle > 0.0) {
            bail!("--settle: must be finite and > 0, got {settle}");
        }
        let spinner = ProgressBar::new_spinner();
        spinner.set_message("designing: grid search for Kp, simulating the nominal move");
        spinner.enable_steady_tick(std::time::Duration::from_millis(120));
        let r = bounds::design_for_settling(&arm, &w, settle, &base.simulation, 91);
        spinner.finish_and_clear();
        let r = r.context("design")?;
        let m = &r.sim.metrics;
        let sim = r.settle.map(|t| (t, [m.peak_torque[0], m.peak_torque[1]]));
        if !matches!(r.settle, Some(t) if t <= settle * 1.02) {
            let got = r.settle.map_or_else(
                || {
                    format!(
                        "not within the simulated {} s",
                        r.sim.trace.samples.last().map_or(0.0, |x| x.t)
                    )
                },
                |t| format!("{t:.2} s"),
            );
            let why = if r.design.stiffness_by.contains(&Binding::TorqueLimit) {
                " because the torque limit caps the stiffness (see `ofpid gains tradeoff`)"
            } else {
                ""
            };
            eprintln!("warning: settling to 0.01 rad: {got}, target {settle} s missed{why}");
        }
        design_toml(&base, &r.design, sim)
    } else {
        let k = a.stiffness.unwrap_or([155.0, 155.0]);
        w.stiffness = Some(Vector::<2>::new(k[0], k[1]));
        let (_, d) = bounds::design_plant(&arm, &w, 91).context("design")?;
        design_toml(&base, &d, None)
    };
    match &a.out {
        Some(p) => {
            std::fs::write(p, &text).with_context(|| format!("{}: cannot write", p.display()))?
        }
        None => print!("{text}"),
    }
    Ok(())
}

fn montecarlo(a: &MonteCarloArgs) -> anyhow::Result<()> {
    if a.runs == 0 {
        bail!("--runs: must be > 0");
    }
    let base = match &a.config {
        Some(p) => Setup::load(p)?.config().clone(),
        None => Preset::Paper.config(),
    };
    let params = ArmParams {
        coulomb: a.coulomb,
        ..base.plant
    };
    let arm = arm_of(&params)?;
    let cfg = match a.gains {
        McGains::Paper => RegulatorConfig::paper(),
        McGains::PaperKp150 => RegulatorConfig::paper_kp150(),
        McGains::Config => {
            if a.config.is_none() {
                bail!("--gains config needs --config FILE");
            }
            base.controller
        }
        McGains::Designed => {
            let w = wishes_of(&base);
            let r = bounds::design_for_settling(&arm, &w, a.settle, &base.simulation, 91)
                .context("design")?;
            r.design.config
        }
    };
    let k = &cfg;
    println!(
        "ofpid gains montecarlo: {:?} gains Kp = [{:.3}, {:.3}], Ki = [{:.3}, {:.3}], Kd = [{:.3}, {:.3}], A = [{:.2}, {:.2}], B = [{:.2}, {:.2}], lambda = {:.5}",
        a.gains, k.kp[0], k.kp[1], k.ki[0], k.ki[1], k.kd[0], k.kd[1], k.a[0], k.a[1], k.b[0], k.b[1], k.lambda
    );
    println!(
        "  {} runs, q0 uniform on [-pi, pi)^2, q0' uniform on [-{m}, {m}]^2 rad/s, seed {}, horizon {} s, substep {} s, Coulomb friction {}",
        a.runs,
        a.seed,
        a.horizon,
        a.substep,
        if a.coulomb { "on" } else { "off" },
        m = a.max_speed
    );
    let spec = MonteCarloSpec {
        runs: a.runs,
        seed: a.seed,
        max_speed: a.max_speed,
        horizon: a.horizon,
        substep: a.substep,
        tol: a.tol,
    };
    let bar = ProgressBar::new(a.runs as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} runs, {elapsed} elapsed, eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mc = studies::monte_carlo(&cfg, &arm, &spec, &|| bar.inc(1));
    bar.finish_and_clear();
    let mc = mc.map_err(|e| anyhow::anyhow!("{e}"))?;
    let converged = mc.converged;
    println!(
        "montecarlo: runs={} converged={} tol={} horizon={} peak_torque={:.1}",
        a.runs, converged, a.tol, a.horizon, mc.peak_torque
    );
    if let Some(s) = mc.slowest_run().map(|r| &r.result) {
        println!(
            "slowest converged: settles to {} rad at t = {:.2} s from q0 = [{:.3}, {:.3}] rad, q0' = [{:.3}, {:.3}] rad/s",
            a.tol,
            s.settle.unwrap_or(f64::NAN),
            s.initial.q[0],
            s.initial.q[1],
            s.initial.dq[0],
            s.initial.dq[1]
        );
    }
    for r in mc.failures().map(|r| &r.result).take(10) {
        println!(
            "not converged: q0 = [{:.3}, {:.3}] rad, q0' = [{:.3}, {:.3}] rad/s, |dq| = {:.4} rad at t = {:.1} s",
            r.initial.q[0], r.initial.q[1], r.initial.dq[0], r.initial.dq[1], r.final_error, r.stopped_at
        );
    }
    if a.require_all && converged < a.runs {
        bail!(
            "{} of {} runs did not converge to {} rad within {} s",
            a.runs - converged,
            a.runs,
            a.tol,
            a.horizon
        );
    }
    Ok(())
}

fn tradeoff(a: &TradeoffArgs) -> anyhow::Result<()> {
    let base = match &a.config {
        Some(p) => Setup::load(p)?.config().clone(),
        None => Preset::Paper.config(),
    };
    if a.stiffness.is_empty() || a.stiffness.iter().any(|k| !(k.is_finite() && *k > 0.0)) {
        bail!("--stiffness: want positive numbers, got {:?}", a.stiffness);
    }
    let arm = arm_of(&base.plant)?;
    let w0 = wishes_of(&base);
    let mut settings = base.simulation;
    settings.duration = a.duration;
    if let Some(h) = a.substep {
        settings = settings.fixed_rk4(h);
    }
    println!(
        "ofpid gains tradeoff: certified gains for q_d = [{:.4}, {:.4}] rad from q0 = [{:.4}, {:.4}] rad, {} s simulated on [plant] (Coulomb friction {})",
        w0.setpoint[0],
        w0.setpoint[1],
        w0.initial_q[0],
        w0.initial_q[1],
        a.duration,
        if base.plant.coulomb { "on" } else { "off" }
    );
    let bar = ProgressBar::new(a.stiffness.len() as u64);
    let wished: Vec<Vector<2>> = a
        .stiffness
        .iter()
        .map(|&k1| Vector::<2>::new(k1, 155.0))
        .collect();
    let rows = studies::tradeoff(&arm, &w0, &wished, &settings, 91, &|| bar.inc(1));
    bar.finish_and_clear();
    let rows = rows.context("design")?;
    println!(
        "{:>8} {:>8} {:>8} {:>8} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8} {:>5}",
        "K1",
        "K2",
        "Kp1",
        "Kp2",
        "peak1 Nm",
        "peak2 Nm",
        "ts1 10m",
        "ts2 10m",
        "ts1 1m",
        "ts2 1m",
        "cert"
    );
    let t = |x: Option<f64>| x.map_or("never".to_string(), |t| format!("{t:.2}"));
    for r in &rows {
        let (m, c) = (&r.metrics, &r.design.config);
        println!(
            "{:>8.0} {:>8.0} {:>8.1} {:>8.1} {:>9.0} {:>9.0} {:>8} {:>8} {:>8} {:>8} {:>5}",
            c.kp[0] + c.ki[0],
            c.kp[1] + c.ki[1],
            c.kp[0],
            c.kp[1],
            m.peak_torque[0],
            m.peak_torque[1],
            t(m.settling_10mrad[0]),
            t(m.settling_10mrad[1]),
            t(m.settling_1mrad[0]),
            t(m.settling_1mrad[1]),
            if r.design.conditions.certified() {
                "yes"
            } else {
                "NO"
            }
        );
    }
    println!("(K = Kp + Ki in N m/rad; ts = settling time in s to 0.01 / 0.001 rad; lambda is fixed by (20))");
    Ok(())
}

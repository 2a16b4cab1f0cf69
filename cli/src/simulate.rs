//! `ofpid simulate`: the closed loop of a preset or a config file, with a metrics table, CSV
//! traces and plots.
//!
//! Without `--noise`, the paper's two cases are run: noise-free, and with the configured
//! `[sensor] noise` amplitude (0.01 rad in the presets) if it is > 0. With `--noise RAD`, one
//! run with that amplitude. Files go to `--out-dir` (default `out/`): `<case>.csv`,
//! `<case>.png` and `saturation.png`. `--csv`/`--plot` name the files; when two cases run,
//! the name must contain `{case}` (replaced by `noise-free` and `noisy`). `--csv -` writes
//! the CSV to standard output (one case only; the table then goes to standard error).
//!
//! Samples stream to the CSV as they are computed and the metrics are computed online, so
//! memory does not grow with the duration; the plots get at most [`PLOT_SAMPLES`] evenly
//! spaced samples. Every file is written to a temporary name and renamed when complete.
//! Ctrl-C or SIGTERM ends the run within one integrator step, even inside a sample (the
//! integrator polls the flag): the CSV of what ran is kept (complete rows), the metrics of
//! that part are printed, and the exit status is 130. A run that diverges
//! (`[simulation] error_bound`, `max_steps`, a state no longer finite) is stopped the same
//! way, with the divergence named on stderr and exit status 1.

use crate::output::{Output, Target};
use crate::plot;
use crate::preset::Preset;
use crate::source::ConfigArgs;
use anyhow::{bail, Context};
use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use ofpid_core::Vector;
use ofpid_plant::{Metrics, MetricsAccumulator, Sample, SimError, Trace};
use ofpid_setup::Setup;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The most samples kept in memory for the plots of one case.
pub const PLOT_SAMPLES: u64 = 20_000;

/// Arguments of `ofpid simulate`.
#[derive(Debug, Args, Default)]
pub struct SimulateArgs {
    /// `--preset` [default: paper], `--config`, `--set`.
    #[command(flatten)]
    pub source: ConfigArgs,
    /// Simulated time [s] [default: `[simulation] duration`, 10 s in the presets].
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    pub duration: Option<f64>,
    /// Run one case with this sensor noise amplitude [rad] instead of the paper's two cases.
    #[arg(long, value_name = "RAD", allow_hyphen_values = true)]
    pub noise: Option<f64>,
    /// Seed of the sensor noise [default: `[sensor] seed`, 1 in the presets].
    #[arg(long, value_name = "N", allow_hyphen_values = true, value_parser = parse_seed)]
    pub seed: Option<u64>,
    /// Simulate the arm without Coulomb friction.
    #[arg(long, conflicts_with = "coulomb")]
    pub no_coulomb: bool,
    /// Simulate the arm with Coulomb friction (the presets' default).
    #[arg(long)]
    pub coulomb: bool,
    /// Desired joint positions [rad], one per joint, e.g. `0.785,1.571` or `pi/4,pi/2`.
    #[arg(long, value_name = "Q1,Q2,...", value_parser = parse_qd, allow_hyphen_values = true)]
    pub qd: Option<Positions>,
    /// CSV of the trace, `-` for standard output; with two cases the name must contain
    /// `{case}` [default: OUT_DIR/<case>.csv].
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
    /// Write every N-th sample to the CSV (the last sample is always written).
    #[arg(long, value_name = "N", default_value_t = 1, allow_hyphen_values = true, value_parser = parse_every)]
    pub csv_every: u64,
    /// Write no CSV.
    #[arg(long, conflicts_with = "csv")]
    pub no_csv: bool,
    /// Plot of errors and torques, PNG or SVG by the extension; with two cases the name must
    /// contain `{case}` [default: OUT_DIR/<case>.png].
    #[arg(long, value_name = "FILE.png|svg")]
    pub plot: Option<PathBuf>,
    /// Draw no plots.
    #[arg(long, conflicts_with = "plot")]
    pub no_plots: bool,
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "out")]
    pub out_dir: PathBuf,
    /// Time span of the plots [s] [default: the whole run].
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    pub plot_span: Option<f64>,
    /// Early window drawn beside the error and torque plots when the span is more than twice
    /// as long [s] (the paper's figures show 2 s); 0: none.
    #[arg(
        long,
        value_name = "S",
        default_value_t = 2.0,
        allow_hyphen_values = true
    )]
    pub plot_early: f64,
}

impl SimulateArgs {
    /// The span options of the plots.
    fn plot_options(&self) -> plot::SpanOptions {
        plot::SpanOptions {
            span: self.plot_span,
            early: self.plot_early,
        }
    }
}

/// One run of the job: a name for its files and its noise amplitude (rad).
#[derive(Debug)]
struct Case {
    name: &'static str,
    noise: f64,
}

/// What one case produced.
#[derive(Debug)]
struct CaseResult<const N: usize> {
    name: &'static str,
    /// measurement noise amplitude (rad)
    noise: f64,
    metrics: Metrics<N>,
    /// samples run (all of them unless interrupted)
    samples: u64,
    /// time of the last sample run (s)
    last_t: f64,
    files: Vec<String>,
    /// why the run stopped early: interrupted, or diverged
    stopped: Option<SimError>,
}

/// Runs the job described by `args`, for the configuration's joint count.
pub fn run(args: &SimulateArgs) -> anyhow::Result<ExitCode> {
    let n = args.source.joints(Preset::Paper)?;
    ofpid_setup::dispatch_joints!(n, run_joints(args), unreachable_joints(n))
}

/// `n` outside 1..=12, which [`ConfigArgs::joints`](crate::source::ConfigArgs::joints)
/// already refuses.
pub fn unreachable_joints<T>(n: usize) -> anyhow::Result<T> {
    bail!(
        "{n} joints: a robot has 1 to {} joints",
        ofpid_plant::MAX_JOINTS
    )
}

/// [`run`] for `N` joints.
fn run_joints<const N: usize>(args: &SimulateArgs) -> anyhow::Result<ExitCode> {
    let setup = configure::<N>(args)?;
    let cfg = setup.config();
    let cases = match args.noise {
        Some(noise) => vec![Case {
            name: if noise > 0.0 { "noisy" } else { "noise-free" },
            noise,
        }],
        None if cfg.sensor.noise > 0.0 => vec![
            Case {
                name: "noise-free",
                noise: 0.0,
            },
            Case {
                name: "noisy",
                noise: cfg.sensor.noise,
            },
        ],
        None => vec![Case {
            name: "noise-free",
            noise: 0.0,
        }],
    };
    let several = cases.len() > 1;
    // every name is checked before anything runs
    let mut targets = Vec::new();
    for case in &cases {
        let csv = match args.no_csv {
            true => None,
            false => Some(output_target(
                args.csv.as_deref(),
                &args.out_dir,
                case.name,
                "csv",
                several,
            )?),
        };
        let plot = match args.no_plots {
            true => None,
            false => Some(output_target(
                args.plot.as_deref(),
                &args.out_dir,
                case.name,
                "png",
                several,
            )?),
        };
        if plot == Some(Target::Stdout) {
            bail!("--plot -: a plot goes to a file (.png or .svg)");
        }
        // a file in a directory that does not exist fails now, not after the run
        for t in [&csv, &plot].into_iter().flatten() {
            if let Target::File(p) = t {
                let dir = p.parent().filter(|d| !d.as_os_str().is_empty());
                if let Some(d) = dir.filter(|d| !d.is_dir() && *d != args.out_dir) {
                    bail!(
                        "{}: cannot write: directory {} does not exist",
                        p.display(),
                        d.display()
                    );
                }
            }
        }
        targets.push((csv, plot));
    }
    let csv_on_stdout = targets.iter().any(|(c, _)| *c == Some(Target::Stdout));
    let writes_out_dir =
        (!args.no_csv && args.csv.is_none()) || (!args.no_plots && args.plot.is_none());
    if writes_out_dir {
        std::fs::create_dir_all(&args.out_dir).map_err(|e| {
            anyhow::anyhow!(
                "{}: cannot create the output directory: {}",
                args.out_dir.display(),
                crate::output::plain(&e)
            )
        })?;
    }
    let stop =
        ofpid_can::rt::install_stop_signals().context("cannot install the Ctrl-C handler")?;
    let mut results = Vec::new();
    for (case, (csv, png)) in cases.iter().zip(&targets) {
        let r = run_case(&setup, case, csv.as_ref(), png.as_ref(), args, stop)?;
        let stopped = r.stopped.is_some() || r.samples < setup.samples(None);
        results.push(r);
        if stopped {
            break;
        }
    }
    let mut files: Vec<String> = results.iter().flat_map(|r| r.files.clone()).collect();
    if !args.no_plots && args.plot.is_none() && !stop.load(Ordering::Relaxed) {
        let c = &cfg.controller;
        let sat = args.out_dir.join("saturation.png");
        plot::saturation(&sat, c.alpha, c.beta, c.delta)?;
        files.push(sat.display().to_string());
    }

    // with the CSV on standard output, everything else goes to standard error
    let mut report: Box<dyn Write> = if csv_on_stdout {
        Box::new(std::io::stderr())
    } else {
        Box::new(std::io::stdout())
    };
    let c = &cfg.controller;
    let qd: Vec<String> = c.setpoint.iter().map(|q| format!("{q:.4}")).collect();
    writeln!(
        report,
        "ofpid simulate: {}q_d = [{}] rad, T = {} s, {} s, Coulomb friction {}",
        match &cfg.plant.urdf {
            Some(u) => format!("{} ({N} joints), ", u.display()),
            None => String::new(),
        },
        qd.join(", "),
        c.sample_period,
        cfg.simulation.duration,
        if cfg.plant.coulomb { "on" } else { "off" }
    )?;
    write_table(&mut report, &results, cfg.simulation.duration)?;
    for f in &files {
        writeln!(report, "wrote {f}")?;
    }
    let diverged = results
        .iter()
        .find_map(|r| r.stopped.filter(SimError::is_divergence).map(|e| (r, e)));
    if let Some((r, e)) = diverged {
        eprintln!(
            "error: case {}: {e}; kept what ran ({} samples: complete CSV rows, metrics of that part)",
            r.name, r.samples
        );
        return Ok(ExitCode::FAILURE);
    }
    if let Some(r) = results.iter().find(|r| r.samples < setup.samples(None)) {
        eprintln!(
            "ofpid simulate: interrupted in case {} at t = {:.3} s after {} of {} samples; \
             kept what ran (complete CSV rows, metrics of that part)",
            r.name,
            r.last_t,
            r.samples,
            setup.samples(None)
        );
        return Ok(ExitCode::from(130));
    }
    Ok(ExitCode::SUCCESS)
}

/// Runs one case, streaming its samples to the CSV and keeping a decimated trace for the
/// plot. Stops early (keeping what ran) when `stop` is set.
fn run_case<const N: usize>(
    setup: &Setup<N>,
    case: &Case,
    csv: Option<&Target>,
    png: Option<&Target>,
    args: &SimulateArgs,
    stop: &'static AtomicBool,
) -> anyhow::Result<CaseResult<N>> {
    let total = setup.samples(None);
    let mut cl = setup
        .closed_loop(case.noise)
        .with_context(|| format!("case {}", case.name))?
        .with_interrupt(stop);
    let mut out = csv.map(Output::create).transpose()?;
    if let Some(o) = out.as_mut() {
        if let Err(e) = writeln!(o.writer(), "{}", Sample::<N>::csv_header()) {
            return Err(o.write_error(&e));
        }
    }
    let stride = total.div_ceil(PLOT_SAMPLES).max(1);
    let mut kept = Vec::new();
    let mut acc = MetricsAccumulator::new();
    let progress = Progress::new(total, case.name);
    let mut last_t = 0.0;
    let mut k = 0;
    let mut stopped = None;
    while k < total {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        let s = match cl.step() {
            Ok(s) => s,
            // Ctrl-C inside the sample, or a divergence: keep what ran
            Err(e @ (SimError::Interrupted { .. } | SimError::Diverged { .. })) => {
                stopped = Some(e);
                break;
            }
            Err(e) => {
                return Err(anyhow::Error::new(e))
                    .with_context(|| format!("case {} at t = {} s", case.name, cl.time()))
            }
        };
        acc.push(&s);
        let last = k + 1 == total;
        if png.is_some() && (k % stride == 0 || last) {
            kept.push(s);
        }
        if let Some(o) = out.as_mut() {
            if k % args.csv_every == 0 || last {
                if let Err(e) = s.write_csv_row(o.writer()) {
                    return Err(o.write_error(&e));
                }
            }
        }
        last_t = s.t;
        k += 1;
        progress.tick(k);
    }
    progress.finish();
    let mut files = Vec::new();
    if let Some(o) = out {
        o.commit()?;
        files.push(csv.map(Target::describe).unwrap_or_default());
    }
    if let Some(Target::File(p)) = png {
        let trace = Trace { samples: kept };
        let title = format!("{} (noise amplitude {} rad)", case.name, case.noise);
        let metrics = acc.finish();
        plot::run(
            p,
            &title,
            &trace,
            setup.controller(),
            &metrics,
            &args.plot_options(),
        )?;
        files.push(p.display().to_string());
    }
    Ok(CaseResult {
        name: case.name,
        noise: case.noise,
        metrics: acc.finish(),
        samples: k,
        last_t,
        files,
        stopped,
    })
}

/// A progress bar on standard error for runs that take more than a second, when it is a
/// terminal; nothing otherwise.
struct Progress {
    bar: ProgressBar,
    started: Instant,
    shown: std::cell::Cell<bool>,
}

impl Progress {
    fn new(total: u64, name: &str) -> Progress {
        let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::hidden());
        if let Ok(style) = ProgressStyle::with_template(
            "{msg:>11} [{bar:40}] {percent:>3}% simulated, {elapsed} elapsed, ETA {eta}",
        ) {
            bar.set_style(style.progress_chars("=> "));
        }
        bar.set_message(name.to_string());
        Progress {
            bar,
            started: Instant::now(),
            shown: std::cell::Cell::new(false),
        }
    }

    fn tick(&self, k: u64) {
        if k % 4096 != 0 {
            return;
        }
        if !self.shown.get()
            && self.started.elapsed() > Duration::from_secs(1)
            && std::io::stderr().is_terminal()
        {
            self.bar.set_draw_target(ProgressDrawTarget::stderr());
            self.shown.set(true);
        }
        self.bar.set_position(k);
    }

    fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

/// The configuration after applying the command-line overrides, resolved.
fn configure<const N: usize>(args: &SimulateArgs) -> anyhow::Result<Setup<N>> {
    let mut cfg = args.source.config::<N>(Preset::Paper)?;
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration {d}: must be finite and > 0 s");
        }
        cfg.simulation.duration = d;
    }
    if let Some(s) = args.seed {
        cfg.sensor.seed = s;
    }
    if args.no_coulomb {
        cfg.plant.coulomb = false;
    }
    if args.coulomb {
        cfg.plant.coulomb = true;
    }
    if let Some(Positions(qd)) = &args.qd {
        if qd.len() != N {
            bail!(
                "--qd: {} position{} given, expected {N}: one per joint",
                qd.len(),
                if qd.len() == 1 { "" } else { "s" }
            );
        }
        cfg.controller.setpoint = Vector::<N>::from_column_slice(qd);
    }
    if let Some(n) = args.noise {
        if !(n.is_finite() && n >= 0.0) {
            bail!("--noise {n}: must be finite and >= 0 rad");
        }
        cfg.sensor.noise = n;
    }
    args.plot_options().check()?;
    if let Some(p) = &args.plot {
        plot::check_format(p)?;
    }
    args.source.resolve(cfg)
}

/// Where one case's file goes: `given` (with `{case}` replaced; required when several cases
/// run), or `out_dir/<case>.<ext>`.
fn output_target(
    given: Option<&Path>,
    out_dir: &Path,
    case: &str,
    ext: &str,
    several: bool,
) -> anyhow::Result<Target> {
    let Some(p) = given else {
        return Ok(Target::File(out_dir.join(format!("{case}.{ext}"))));
    };
    let text = p.to_string_lossy();
    if several {
        if text == "-" {
            bail!("-: two cases run (noise-free and noisy): standard output takes one; choose one with --noise");
        }
        if !text.contains("{case}") {
            bail!(
                "{text}: two cases run (noise-free and noisy): put {{case}} in the name, e.g. run-{{case}}.{ext}, or choose one case with --noise"
            );
        }
    }
    Ok(Target::parse(Path::new(&text.replace("{case}", case))))
}

/// A settling time in the table: `never` if the last sample is outside the band; with
/// measurement noise, `late` if the error entered the band only in the last tenth of the run
/// (noise drops into a band of its own size by chance: too short a stay to call it settled).
fn settling(t: Option<f64>, duration: f64, noisy: bool) -> String {
    match t {
        None => "never".into(),
        Some(t) if noisy && t > 0.9 * duration => "late".into(),
        Some(t) => format!("{t:.3}"),
    }
}

fn write_table<const N: usize>(
    w: &mut dyn Write,
    results: &[CaseResult<N>],
    duration: f64,
) -> std::io::Result<()> {
    writeln!(
        w,
        "{:<11} {:>5} {:>14} {:>15} {:>14} {:>15} {:>17} {:>12}",
        "case",
        "joint",
        "peak|tau| N m",
        "overshoot rad",
        "t_s(0.01) s",
        "t_s(0.001) s",
        "final error rad",
        "IAE rad s"
    )?;
    for r in results {
        let m = &r.metrics;
        let ran = if r.samples > 0 { r.last_t } else { duration };
        for j in 0..N {
            writeln!(
                w,
                "{:<11} {:>5} {:>14.2} {:>15.4} {:>14} {:>15} {:>17.3e} {:>12.4}",
                r.name,
                j + 1,
                m.peak_torque[j],
                m.overshoot[j],
                settling(m.settling_10mrad[j], ran, r.noise > 0.0),
                settling(m.settling_1mrad[j], ran, r.noise > 0.0),
                m.final_error[j],
                m.iae[j]
            )?;
        }
    }
    Ok(())
}

/// A noise seed: a whole number >= 0.
fn parse_seed(s: &str) -> Result<u64, String> {
    match s.trim().parse::<i128>() {
        Ok(v) if (0..=u64::MAX as i128).contains(&v) => Ok(v as u64),
        Ok(_) => Err(format!(
            "{s}: a seed must be a whole number >= 0 (at most 2^64 - 1)"
        )),
        Err(_) => Err(format!("{s:?}: a seed must be a whole number >= 0")),
    }
}

/// A CSV stride: a whole number >= 1.
fn parse_every(s: &str) -> Result<u64, String> {
    match s.trim().parse::<i128>() {
        Ok(v) if (1..=u64::MAX as i128).contains(&v) => Ok(v as u64),
        _ => Err(format!(
            "{s}: must be a whole number >= 1 (every N-th sample)"
        )),
    }
}

/// Joint positions given on the command line (rad, one per joint).
#[derive(Debug, Clone, PartialEq)]
pub struct Positions(pub Vec<f64>);

/// Parses `Q1,Q2,...` (rad, one per joint); each may be a number or a multiple of pi such as
/// `pi/4`, `-pi/2`, `3pi/4`, `0.5*pi`.
pub fn parse_qd(s: &str) -> Result<Positions, String> {
    if s.trim().is_empty() {
        return Err("expected positions Q1,Q2,... in rad, one per joint".into());
    }
    s.split(',')
        .map(str::trim)
        .map(parse_angle)
        .collect::<Result<_, _>>()
        .map(Positions)
}

fn parse_angle(s: &str) -> Result<f64, String> {
    let bad = || format!("{s:?} is not an angle in rad (a number, or like pi/4, -3pi/4)");
    let v = match s.split_once("pi") {
        None => s.parse::<f64>().map_err(|_| bad())?,
        Some((coef, div)) => {
            let coef = coef.trim_end_matches('*');
            let k = match coef {
                "" => 1.0,
                "-" => -1.0,
                c => c.parse::<f64>().map_err(|_| bad())?,
            };
            let d = match div.strip_prefix('/') {
                Some(d) => d.parse::<f64>().map_err(|_| bad())?,
                None if div.is_empty() => 1.0,
                None => return Err(bad()),
            };
            k * std::f64::consts::PI / d
        }
    };
    if v.is_finite() {
        Ok(v)
    } else {
        Err(bad())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn qd_parsing() {
        assert_eq!(parse_qd("pi/4,pi/2").unwrap().0, [PI / 4.0, PI / 2.0]);
        assert_eq!(parse_qd("-3pi/4, 0.5").unwrap().0, [-3.0 * PI / 4.0, 0.5]);
        assert_eq!(parse_qd("0.5*pi,-pi").unwrap().0, [PI / 2.0, -PI]);
        assert_eq!(parse_qd("1").unwrap().0, [1.0]);
        assert_eq!(parse_qd("1,2,pi").unwrap().0, [1.0, 2.0, PI]);
        assert!(parse_qd("").is_err());
        assert!(parse_qd("1,,2").is_err());
        assert!(parse_qd("x,1").is_err());
        assert!(parse_qd("pi/0,1").is_err());
    }

    #[test]
    fn case_names_fill_the_placeholder() {
        let out = Path::new("out");
        assert_eq!(
            output_target(None, out, "noisy", "csv", true).unwrap(),
            Target::File("out/noisy.csv".into())
        );
        assert_eq!(
            output_target(Some(Path::new("a/r.csv")), out, "noisy", "csv", false).unwrap(),
            Target::File("a/r.csv".into())
        );
        assert_eq!(
            output_target(Some(Path::new("a/r-{case}.csv")), out, "noisy", "csv", true).unwrap(),
            Target::File("a/r-noisy.csv".into())
        );
        assert_eq!(
            output_target(Some(Path::new("-")), out, "noisy", "csv", false).unwrap(),
            Target::Stdout
        );
        let e = output_target(Some(Path::new("a/r.csv")), out, "noisy", "csv", true)
            .unwrap_err()
            .to_string();
        assert!(e.contains("{case}"), "{e}");
        assert!(output_target(Some(Path::new("-")), out, "noisy", "csv", true).is_err());
    }

    #[test]
    fn seeds_and_strides_are_validated() {
        assert_eq!(parse_seed("7").unwrap(), 7);
        assert!(parse_seed("-1").unwrap_err().contains(">= 0"));
        assert!(parse_seed("x").is_err());
        assert_eq!(parse_every("10").unwrap(), 10);
        assert!(parse_every("0").is_err());
        assert!(parse_every("-3").unwrap_err().contains(">= 1"));
    }
}

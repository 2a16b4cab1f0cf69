//! `ofpid simulate`: the closed loop of a preset or a config file, with a metrics table, CSV
//! traces and PNG plots.
//!
//! Without `--noise`, the paper's two cases are run: noise-free, and with the configured
//! `[sensor] noise` amplitude (0.01 rad in the presets) if it is > 0. With `--noise RAD`, one
//! run with that amplitude. Files go to `--out-dir` (default `out/`): `<case>.csv`,
//! `<case>.png` and `saturation.png`; `--csv`/`--plot` name the files of a single case (with
//! two cases, `-<case>` is inserted before the extension).

use crate::plot;
use crate::preset::Preset;
use anyhow::Context;
use clap::Args;
use ofpid_core::Vector;
use ofpid_plant::{Metrics, SimResult};
use ofpid_setup::{Config, Setting, Setup};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Arguments of `ofpid simulate`.
#[derive(Debug, Args, Default)]
pub struct SimulateArgs {
    /// Built-in configuration to start from (a `--config` file changes it) [default: paper].
    #[arg(long, value_enum)]
    pub preset: Option<Preset>,
    /// Configuration file: the settings it names change the preset (see `ofpid preset paper`
    /// for every setting).
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Change one setting after the file, e.g. `--set controller.lambda=0.5` (repeatable).
    #[arg(long = "set", value_name = "SECTION.FIELD=VALUE")]
    pub set: Vec<Setting>,
    /// Simulated time [s].
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    pub duration: Option<f64>,
    /// Run one case with this sensor noise amplitude [rad] instead of the paper's two cases.
    #[arg(long, value_name = "RAD", allow_hyphen_values = true)]
    pub noise: Option<f64>,
    /// Seed of the sensor noise.
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Simulate the arm without Coulomb friction.
    #[arg(long)]
    pub no_coulomb: bool,
    /// Desired joint positions [rad], e.g. `0.785,1.571` or `pi/4,pi/2`.
    #[arg(long, value_name = "Q1,Q2", value_parser = parse_qd, allow_hyphen_values = true)]
    pub qd: Option<[f64; 2]>,
    /// CSV file of the trace (t,q1,q2,tau1,tau2,...) [default: OUT_DIR/<case>.csv].
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
    /// Plot of errors and torques, PNG or SVG by the extension [default: OUT_DIR/<case>.png].
    #[arg(long, value_name = "FILE.png|svg")]
    pub plot: Option<PathBuf>,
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
struct Case {
    name: &'static str,
    noise: f64,
}

/// Runs the job described by `args`.
pub fn run(args: &SimulateArgs) -> anyhow::Result<()> {
    let setup = configure(args)?;
    let cfg = setup.config();
    let cases = match args.noise {
        Some(noise) => vec![Case {
            name: if noise > 0.0 { "noisy" } else { "noise-free" },
            noise,
        }],
        None if cfg.sensor.noise > 0.0 => {
            vec![
                Case {
                    name: "noise-free",
                    noise: 0.0,
                },
                Case {
                    name: "noisy",
                    noise: cfg.sensor.noise,
                },
            ]
        }
        None => vec![Case {
            name: "noise-free",
            noise: 0.0,
        }],
    };
    std::fs::create_dir_all(&args.out_dir)
        .with_context(|| format!("{}: cannot create", args.out_dir.display()))?;
    let several = cases.len() > 1;
    let mut results = Vec::new();
    for case in &cases {
        let res = setup
            .simulate(case.noise, None)
            .with_context(|| format!("case {}", case.name))?;
        let csv = output_path(
            args.csv.as_deref(),
            &args.out_dir,
            case.name,
            "csv",
            several,
        );
        let file =
            File::create(&csv).with_context(|| format!("{}: cannot create", csv.display()))?;
        res.trace
            .write_csv(BufWriter::new(file))
            .with_context(|| format!("{}: cannot write", csv.display()))?;
        let png = output_path(
            args.plot.as_deref(),
            &args.out_dir,
            case.name,
            "png",
            several,
        );
        let title = format!("{} (noise amplitude {} rad)", case.name, case.noise);
        let opts = args.plot_options();
        plot::run(
            &png,
            &title,
            &res.trace,
            &cfg.controller,
            &res.metrics,
            &opts,
        )?;
        results.push((case, res, csv, png));
    }
    let c = &cfg.controller;
    let sat_ext = match args.plot.as_deref().and_then(Path::extension) {
        Some(e) if e.eq_ignore_ascii_case("svg") => "svg",
        _ => "png",
    };
    let sat_png = args.out_dir.join(format!("saturation.{sat_ext}"));
    plot::saturation(&sat_png, c.alpha, c.beta, c.delta)?;

    println!(
        "ofpid simulate: q_d = [{:.4}, {:.4}] rad, T = {} s, {} s, Coulomb friction {}",
        c.setpoint[0],
        c.setpoint[1],
        c.sample_period,
        cfg.simulation.duration,
        if cfg.plant.coulomb { "on" } else { "off" }
    );
    print_table(results.iter().map(|(case, res, _, _)| (case.name, res)));
    for (_, _, csv, png) in &results {
        println!("wrote {} and {}", csv.display(), png.display());
    }
    println!("wrote {}", sat_png.display());
    Ok(())
}

/// The configuration after applying the command-line overrides, resolved.
fn configure(args: &SimulateArgs) -> anyhow::Result<Setup> {
    let base = args.preset.unwrap_or_default().config();
    let mut cfg = match &args.config {
        Some(path) => Config::load_over(&base, path, &args.set)?,
        None => Config::parse_over(&base, "", &args.set)?,
    };
    if let Some(d) = args.duration {
        cfg.simulation.duration = d;
    }
    if let Some(s) = args.seed {
        cfg.sensor.seed = s;
    }
    if args.no_coulomb {
        cfg.plant.coulomb = false;
    }
    if let Some([q1, q2]) = args.qd {
        cfg.controller.setpoint = Vector::<2>::new(q1, q2);
    }
    if let Some(n) = args.noise {
        cfg.sensor.noise = n;
    }
    args.plot_options().check()?;
    if let Some(p) = &args.plot {
        plot::check_format(p)?;
    }
    let setup = Setup::new(cfg);
    Ok(match &args.config {
        Some(path) => setup.map_err(|e| e.in_file(path))?,
        None => setup?,
    })
}

/// `given` (with `-<case>` before the extension if there are several cases), or
/// `out_dir/<case>.<ext>`.
fn output_path(
    given: Option<&Path>,
    out_dir: &Path,
    case: &str,
    ext: &str,
    several: bool,
) -> PathBuf {
    match given {
        None => out_dir.join(format!("{case}.{ext}")),
        Some(p) if !several => p.to_path_buf(),
        Some(p) => {
            let stem = p
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            let ext = p
                .extension()
                .map(|e| e.to_string_lossy().into_owned())
                .unwrap_or_else(|| ext.to_string());
            p.with_file_name(format!("{stem}-{case}.{ext}"))
        }
    }
}

fn print_table<'a>(rows: impl Iterator<Item = (&'a str, &'a SimResult<2>)>) {
    println!(
        "{:<11} {:>5} {:>14} {:>15} {:>14} {:>15} {:>17} {:>12}",
        "case",
        "joint",
        "peak|tau| N m",
        "overshoot rad",
        "t_s(0.01) s",
        "t_s(0.001) s",
        "final error rad",
        "IAE rad s"
    );
    for (name, res) in rows {
        let m: &Metrics<2> = &res.metrics;
        for j in 0..2 {
            let ts = |t: Option<f64>| t.map_or("never".to_string(), |t| format!("{t:.3}"));
            println!(
                "{:<11} {:>5} {:>14.2} {:>15.4} {:>14} {:>15} {:>17.3e} {:>12.4}",
                name,
                j + 1,
                m.peak_torque[j],
                m.overshoot[j],
                ts(m.settling_10mrad[j]),
                ts(m.settling_1mrad[j]),
                m.final_error[j],
                m.iae[j]
            );
        }
    }
}

/// Parses `Q1,Q2` (rad); each may be a number or a multiple of pi such as `pi/4`, `-pi/2`,
/// `3pi/4`, `0.5*pi`.
pub fn parse_qd(s: &str) -> Result<[f64; 2], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [a, b] = parts.as_slice() else {
        return Err(format!("expected two positions Q1,Q2 in rad, got {s:?}"));
    };
    Ok([parse_angle(a)?, parse_angle(b)?])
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
        assert_eq!(parse_qd("pi/4,pi/2").unwrap(), [PI / 4.0, PI / 2.0]);
        assert_eq!(parse_qd("-3pi/4, 0.5").unwrap(), [-3.0 * PI / 4.0, 0.5]);
        assert_eq!(parse_qd("0.5*pi,-pi").unwrap(), [PI / 2.0, -PI]);
        assert!(parse_qd("1").is_err());
        assert!(parse_qd("1,2,3").is_err());
        assert!(parse_qd("x,1").is_err());
        assert!(parse_qd("pi/0,1").is_err());
    }

    #[test]
    fn output_paths() {
        let out = Path::new("out");
        assert_eq!(
            output_path(None, out, "noisy", "csv", true),
            Path::new("out/noisy.csv")
        );
        assert_eq!(
            output_path(Some(Path::new("a/r.csv")), out, "noisy", "csv", false),
            Path::new("a/r.csv")
        );
        assert_eq!(
            output_path(Some(Path::new("a/r.csv")), out, "noisy", "csv", true),
            Path::new("a/r-noisy.csv")
        );
    }
}

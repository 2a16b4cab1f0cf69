//! `ofpid plot`: overlays CSV traces written by `ofpid simulate` or `ofpid drive` (e.g. a bus
//! run against its simulation) in one figure, and prints their largest differences.
//!
//! Columns are read by name from the header (`t`, then `q1`, `q2`, `tau1`, ... in any order
//! and number). The first file is the reference: every other file is compared with it, column
//! by column, over the time span both cover. Where the sample times are the same, samples are
//! compared one to one; otherwise the file with more samples in the common span is
//! interpolated linearly at the times of the other.

use crate::plot::{self, Curve, Dash, Figure, LegendKind, Panel, COLOURS, WIDTH};
use anyhow::{anyhow, bail};
use clap::Args;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// Arguments of `ofpid plot`.
#[derive(Debug, Args)]
pub struct PlotArgs {
    /// CSV files of `ofpid simulate` or `ofpid drive` (header `t,q1,q2,tau1,tau2,...`); the
    /// first is the reference of the differences.
    #[arg(required = true, value_name = "FILE.csv")]
    pub files: Vec<PathBuf>,
    /// Figure to write, PNG or SVG by the extension.
    #[arg(long, value_name = "FILE.png|svg", default_value = "plot.png")]
    pub out: PathBuf,
    /// Plot only this joint (1, 2, ...) [default: every joint].
    #[arg(long, value_name = "J")]
    pub joint: Option<usize>,
}

/// The quantities plotted, in order: column name without the joint number, caption, y axis.
const QUANTITIES: [(&str, &str, &str); 5] = [
    ("q", "Position q", "Position [rad]"),
    ("e", "Position error q - q_d", "Position error [rad]"),
    ("tau", "Commanded torque tau", "Torque [N m]"),
    ("v", "Velocity estimate v", "Velocity [rad/s]"),
    ("integral", "Saturated integral", "Integral [rad s]"),
];

/// One CSV file, column by column.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    /// File name as given.
    pub path: PathBuf,
    /// Column names from the header.
    pub names: Vec<String>,
    /// Values, one vector per column.
    pub columns: Vec<Vec<f64>>,
}

impl Table {
    /// Parses CSV `text` read from `path`.
    pub fn parse(path: &Path, text: &str) -> anyhow::Result<Self> {
        let p = path.display();
        let mut lines = text.lines().enumerate();
        let Some((_, header)) = lines.find(|(_, l)| !l.trim().is_empty()) else {
            bail!("{p}: empty file, expected a header line such as t,q1,q2,tau1,tau2");
        };
        let names: Vec<String> = header.split(',').map(|s| s.trim().to_string()).collect();
        if !names.iter().any(|n| n == "t") {
            bail!("{p}: the header has no column t (time in s): {header}");
        }
        for (i, n) in names.iter().enumerate() {
            if n.is_empty() {
                bail!("{p}: column {} of the header has no name", i + 1);
            }
            if names[..i].contains(n) {
                bail!("{p}: the header names column {n} twice");
            }
        }
        let mut columns = vec![Vec::new(); names.len()];
        let mut line_numbers = Vec::new();
        for (k, line) in lines {
            let n = k + 1;
            if line.trim().is_empty() {
                continue;
            }
            line_numbers.push(n);
            let fields: Vec<&str> = line.split(',').collect();
            if fields.len() != names.len() {
                bail!(
                    "{p}, line {n}: {} values, but the header names {} columns",
                    fields.len(),
                    names.len()
                );
            }
            for ((field, name), col) in fields.iter().zip(&names).zip(&mut columns) {
                let v: f64 = field.trim().parse().map_err(|_| {
                    anyhow!(
                        "{p}, line {n}: {:?} in column {name} is not a number",
                        field.trim()
                    )
                })?;
                col.push(v);
            }
        }
        let table = Self {
            path: path.to_path_buf(),
            names,
            columns,
        };
        let t = table.column("t").unwrap_or_default();
        if t.is_empty() {
            bail!("{p}: no data rows after the header");
        }
        for (i, w) in t.windows(2).enumerate() {
            if w[1] <= w[0] || w[1].is_nan() {
                bail!(
                    "{p}, line {}: time {} s does not come after {} s",
                    line_numbers[i + 1],
                    w[1],
                    w[0]
                );
            }
        }
        Ok(table)
    }

    /// Reads and parses the CSV file at `path`.
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| anyhow!("{}: cannot read: {e}", path.display()))?;
        Self::parse(path, &text)
    }

    /// The values of column `name`, if there is one.
    pub fn column(&self, name: &str) -> Option<&[f64]> {
        let i = self.names.iter().position(|n| n == name)?;
        Some(&self.columns[i])
    }

    fn t(&self) -> &[f64] {
        self.column("t").unwrap_or_default()
    }
}

/// How two files' samples were paired.
#[derive(Debug, Clone, PartialEq)]
pub enum Matching {
    /// The same sample times in the common span.
    SameTimes,
    /// The file with more samples (`true`: the second) was interpolated at the other's times.
    Interpolated {
        /// The second file was interpolated (else the first).
        second: bool,
    },
}

/// The largest difference of two files over their common span.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    /// Common time span `[t0, t1]` (s).
    pub span: (f64, f64),
    /// Number of compared times.
    pub times: usize,
    /// How they were paired.
    pub matching: Matching,
    /// Per common column: name, `max |B - A|`, and the time where it occurs (s).
    pub columns: Vec<(String, f64, f64)>,
}

/// Linear interpolation of `(ts, ys)` at `t` (within the range of `ts`); `hint` is where the
/// search starts (the times asked for increase).
fn interpolate(ts: &[f64], ys: &[f64], t: f64, hint: &mut usize) -> f64 {
    while *hint + 1 < ts.len() && ts[*hint + 1] < t {
        *hint += 1;
    }
    let i = *hint;
    if i + 1 >= ts.len() || t <= ts[i] {
        return ys[i];
    }
    let w = (t - ts[i]) / (ts[i + 1] - ts[i]);
    ys[i] + w.clamp(0.0, 1.0) * (ys[i + 1] - ys[i])
}

/// Compares `b` with `a` over their common time span.
pub fn compare(a: &Table, b: &Table) -> anyhow::Result<Comparison> {
    let common: Vec<&String> = a
        .names
        .iter()
        .filter(|n| *n != "t" && b.names.contains(n))
        .collect();
    if common.is_empty() {
        bail!(
            "{} and {} have no column in common besides t: nothing to compare",
            a.path.display(),
            b.path.display()
        );
    }
    let (ta, tb) = (a.t(), b.t());
    let t0 = ta[0].max(tb[0]);
    let t1 = ta[ta.len() - 1].min(tb[tb.len() - 1]);
    if t0 > t1 {
        bail!(
            "{} ({}-{} s) and {} ({}-{} s) share no time span",
            a.path.display(),
            ta[0],
            ta[ta.len() - 1],
            b.path.display(),
            tb[0],
            tb[tb.len() - 1]
        );
    }
    let within = |ts: &[f64]| -> (usize, usize) {
        let lo = ts.partition_point(|&t| t < t0 - 1e-9 * t0.abs().max(1.0));
        let hi = ts.partition_point(|&t| t <= t1 + 1e-9 * t1.abs().max(1.0));
        (lo, hi)
    };
    let (alo, ahi) = within(ta);
    let (blo, bhi) = within(tb);
    let same = ahi - alo == bhi - blo
        && ta[alo..ahi]
            .iter()
            .zip(&tb[blo..bhi])
            .all(|(x, y)| (x - y).abs() <= 1e-9 * x.abs().max(1.0));
    // The reference times: those of the file with fewer samples in the span.
    let second_interpolated = !same && (bhi - blo) > (ahi - alo);
    let (times, matching) = if same {
        (&ta[alo..ahi], Matching::SameTimes)
    } else if second_interpolated {
        (&ta[alo..ahi], Matching::Interpolated { second: true })
    } else {
        (&tb[blo..bhi], Matching::Interpolated { second: false })
    };
    let mut columns = Vec::new();
    for name in common {
        let (ya, yb) = (a.column(name).unwrap(), b.column(name).unwrap());
        let (mut ha, mut hb) = (0, 0);
        let mut worst = (f64::NAN, f64::NAN);
        for (k, &t) in times.iter().enumerate() {
            let (va, vb) = match matching {
                Matching::SameTimes => (ya[alo + k], yb[blo + k]),
                Matching::Interpolated { second: true } => {
                    (ya[alo + k], interpolate(tb, yb, t, &mut hb))
                }
                Matching::Interpolated { second: false } => {
                    (interpolate(ta, ya, t, &mut ha), yb[blo + k])
                }
            };
            let d = (vb - va).abs();
            if d.is_finite() && (worst.0.is_nan() || d > worst.0) {
                worst = (d, t);
            }
        }
        columns.push((name.clone(), worst.0, worst.1));
    }
    Ok(Comparison {
        span: (t0, t1),
        times: times.len(),
        matching,
        columns,
    })
}

/// The overlay figure.
struct Overlay {
    title: String,
    key: Vec<(String, RGBColor, LegendKind)>,
    panels: Vec<Vec<Panel>>,
}

const HEAD: u32 = 70;
const ROW: u32 = 260;

impl Figure for Overlay {
    fn size(&self) -> (u32, u32) {
        (WIDTH, HEAD + ROW * self.panels.len() as u32)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let (head, mut rest) = root.split_vertically(HEAD);
        let centre = TextStyle::from((plot::FONT, 22).into_font()).pos(
            plotters::style::text_anchor::Pos::new(
                plotters::style::text_anchor::HPos::Center,
                plotters::style::text_anchor::VPos::Top,
            ),
        );
        head.draw(&Text::new(
            self.title.as_str(),
            (WIDTH as i32 / 2, 8),
            centre,
        ))
        .map_err(|e| e.to_string())?;
        plot::draw_key(&head, 50, &self.key)?;
        for row in &self.panels {
            let (area, r) = rest.split_vertically(ROW);
            rest = r;
            let cells = area.split_evenly((1, row.len()));
            for (cell, p) in cells.iter().zip(row) {
                plot::draw_panel(cell, p)?;
            }
        }
        Ok(())
    }
}

/// `name` split into the quantity and the joint number: `tau2` -> `("tau", 2)`.
fn split_joint(name: &str) -> Option<(&str, usize)> {
    let digits = name.len() - name.trim_end_matches(|c: char| c.is_ascii_digit()).len();
    if digits == 0 || digits == name.len() {
        return None;
    }
    let (base, j) = name.split_at(name.len() - digits);
    Some((base, j.parse().ok()?))
}

fn label(path: &Path, all: &[Table]) -> String {
    let name = path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let clash = all
        .iter()
        .filter(|t| t.path.file_name() == path.file_name())
        .count()
        > 1;
    if clash {
        path.display().to_string()
    } else {
        name
    }
}

/// Runs `ofpid plot`.
pub fn run(args: &PlotArgs) -> anyhow::Result<()> {
    plot::check_format(&args.out)?;
    let tables: Vec<Table> = args
        .files
        .iter()
        .map(|p| Table::read(p))
        .collect::<anyhow::Result<_>>()?;
    let mut joints: Vec<usize> = tables
        .iter()
        .flat_map(|t| t.names.iter().filter_map(|n| split_joint(n)))
        .filter(|(base, _)| QUANTITIES.iter().any(|q| q.0 == *base))
        .map(|(_, j)| j)
        .collect();
    joints.sort_unstable();
    joints.dedup();
    if let Some(j) = args.joint {
        if !joints.contains(&j) {
            bail!(
                "--joint {j}: no file has a column of joint {j} (such as q{j} or tau{j}); joints found: {}",
                if joints.is_empty() { "none".to_string() } else {
                    joints.iter().map(|j| j.to_string()).collect::<Vec<_>>().join(", ")
                }
            );
        }
        joints = vec![j];
    }
    if joints.is_empty() {
        bail!("none of the files has a column to plot (q1, e1, tau1, v1, integral1, ...)");
    }

    // Differences against the first file.
    let reference = &tables[0];
    for other in &tables[1..] {
        let c = compare(reference, other)?;
        let (a, b) = (label(&reference.path, &tables), label(&other.path, &tables));
        let how = match c.matching {
            Matching::SameTimes => {
                format!("{} common sample times, compared one to one", c.times)
            }
            Matching::Interpolated { second } => {
                let (fine, coarse) = if second { (&b, &a) } else { (&a, &b) };
                format!(
                    "sample times differ: {fine} interpolated linearly at the {} sample times of {coarse}",
                    c.times
                )
            }
        };
        println!(
            "{b} - {a}, over the common span {}-{} s ({how}):",
            plot::num3(c.span.0),
            plot::num3(c.span.1)
        );
        println!("  {:<14} {:>14} {:>12}", "column", "max |diff|", "at t [s]");
        for (name, d, t) in &c.columns {
            if d.is_nan() {
                println!("  {name:<14} {:>14} {:>12}", "no values", "");
            } else {
                println!("  {name:<14} {d:>14.6e} {t:>12.4}");
            }
        }
    }

    // The figure: a row per quantity that some file has, a column per joint.
    let t0 = tables
        .iter()
        .map(|t| t.t()[0])
        .fold(f64::INFINITY, f64::min);
    let t1 = tables
        .iter()
        .map(|t| t.t()[t.t().len() - 1])
        .fold(f64::NEG_INFINITY, f64::max);
    let x = (t0, t1.max(t0 + 1e-3));
    let style = |i: usize| {
        (
            COLOURS[i % COLOURS.len()],
            [Dash::Solid, Dash::Dashed, Dash::Dotted][i / COLOURS.len() % 3],
        )
    };
    let mut panels = Vec::new();
    for (base, caption, ylabel) in QUANTITIES {
        let row: Vec<Panel> = joints
            .iter()
            .map(|&j| {
                let name = format!("{base}{j}");
                let mut p = Panel::new(format!("{caption}, joint {j} (column {name})"), ylabel, x);
                for (i, t) in tables.iter().enumerate() {
                    if let Some(ys) = t.column(&name) {
                        let (colour, dash) = style(i);
                        p.curves.push(Curve {
                            label: None,
                            colour,
                            dash,
                            // the first file underneath, wider: identical curves stay visible
                            width: if i == 0 { 2 } else { 1 },
                            pts: plot::envelope(
                                t.t().iter().copied().zip(ys.iter().copied()),
                                x.0,
                                x.1,
                                2000,
                            ),
                        });
                    }
                }
                p
            })
            .collect();
        if row.iter().any(|p| !p.curves.is_empty()) {
            panels.push(row);
        }
    }
    let key = tables
        .iter()
        .enumerate()
        .map(|(i, t)| {
            let (colour, dash) = style(i);
            (label(&t.path, &tables), colour, LegendKind::Line(dash))
        })
        .collect();
    let names: Vec<String> = tables.iter().map(|t| label(&t.path, &tables)).collect();
    let fig = Overlay {
        title: format!("ofpid plot: {}", names.join(", ")),
        key,
        panels,
    };
    plot::render(&args.out, &fig)?;
    println!("wrote {}", args.out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(name: &str, text: &str) -> Table {
        Table::parse(Path::new(name), text).unwrap()
    }

    #[test]
    fn columns_are_read_by_name() {
        let t = table("a.csv", "tau1,t,q1\n1,0,0.5\n2,0.5,0.25\n");
        assert_eq!(t.column("t").unwrap(), [0.0, 0.5]);
        assert_eq!(t.column("q1").unwrap(), [0.5, 0.25]);
        assert!(t.column("q2").is_none());
    }

    #[test]
    fn bad_files_give_sentences() {
        let err = |text: &str| {
            Table::parse(Path::new("x.csv"), text)
                .unwrap_err()
                .to_string()
        };
        assert_eq!(
            err("t,q1\n0,1\n0.1,abc\n"),
            "x.csv, line 3: \"abc\" in column q1 is not a number"
        );
        assert_eq!(
            err("t,q1\n0,1,2\n"),
            "x.csv, line 2: 3 values, but the header names 2 columns"
        );
        assert!(err("").contains("empty file"));
        assert!(err("q1,q2\n1,2\n").contains("no column t"));
        assert!(err("t,q1\n0,1\n0,2\n").contains("line 3: time 0 s does not come after 0 s"));
        assert!(err("\nt,q1\n\n0,1\n-1,2\n").contains("line 5: time -1 s does not come"));
    }

    #[test]
    fn same_times_are_compared_one_to_one() {
        let a = table("a.csv", "t,q1,tau1\n0,0,1\n1,1,1\n2,2,1\n");
        let b = table("b.csv", "t,q1,v1\n0,0.5,0\n1,1.25,0\n2,2.5,0\n3,9,0\n");
        let c = compare(&a, &b).unwrap();
        assert_eq!(c.matching, Matching::SameTimes);
        assert_eq!(c.span, (0.0, 2.0));
        assert_eq!(c.times, 3);
        assert_eq!(c.columns, vec![("q1".to_string(), 0.5, 0.0)]);
    }

    #[test]
    fn other_times_are_interpolated() {
        // b is a ramp sampled twice as often, offset by 0.1: the difference is 0.1 everywhere.
        let a = table("a.csv", "t,q1\n0,0\n1,1\n2,2\n");
        let b = table("b.csv", "t,q1\n0,0.1\n0.5,0.6\n1,1.1\n1.5,1.6\n2,2.1\n");
        let c = compare(&a, &b).unwrap();
        assert_eq!(c.matching, Matching::Interpolated { second: true });
        assert_eq!(c.times, 3);
        assert!((c.columns[0].1 - 0.1).abs() < 1e-12, "{c:?}");
    }

    #[test]
    fn no_common_columns_is_an_error() {
        let a = table("a.csv", "t,q1\n0,0\n");
        let b = table("b.csv", "t,tau1\n0,0\n");
        let e = compare(&a, &b).unwrap_err().to_string();
        assert!(e.contains("no column in common"), "{e}");
    }

    #[test]
    fn joint_numbers() {
        assert_eq!(split_joint("tau_applied2"), Some(("tau_applied", 2)));
        assert_eq!(split_joint("q12"), Some(("q", 12)));
        assert_eq!(split_joint("t"), None);
        assert_eq!(split_joint("12"), None);
    }
}

//! PNG figures in the style of the paper: Fig. 1 (the potential `S` and the saturated
//! function `s`) and Figs. 2-4 (position errors and input torques over time).
//!
//! Text uses DejaVu Sans embedded in the binary (crate `dejavu`), so no system font is needed.

use anyhow::anyhow;
use ofpid_core::Saturation;
use ofpid_plant::Trace;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

const FONT: &str = "sans-serif";
const JOINT_COLOURS: [RGBColor; 2] = [RGBColor(0, 90, 200), RGBColor(210, 60, 30)];

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // DejaVu Sans is a valid TrueType font; a failure would only lose the labels.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
    });
}

fn err<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> anyhow::Error + '_ {
    move |e| anyhow!("{}: cannot draw: {e}", path.display())
}

/// Fig. 1: `S(x)` (left) and `s(x)` (right) over `x` in [-2, 2] rad with the given `beta`
/// and `delta`, for `alpha` = 0.5 (solid black) and 1.5 (dashed black) as in the paper,
/// and for the controller's own `alpha` (blue) if it is another one.
pub fn saturation(path: &Path, alpha: f64, beta: f64, delta: f64) -> anyhow::Result<()> {
    let mut alphas = vec![0.5, 1.5];
    if !alphas.contains(&alpha) {
        alphas.push(alpha);
    }
    register_font();
    let root = BitMapBackend::new(path, (1200, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(err(path))?;
    let title = format!("Saturated function, beta = {beta}, delta = {delta}");
    let root = root.titled(&title, (FONT, 24)).map_err(err(path))?;
    let panels = root.split_evenly((1, 2));
    let sats: Vec<(f64, Saturation)> = alphas
        .iter()
        .map(|&a| Saturation::new(a, beta, delta).map(|s| (a, s)))
        .collect::<Result<_, _>>()?;
    let xs: Vec<f64> = (0..=800).map(|i| -2.0 + 4.0 * i as f64 / 800.0).collect();
    type Curve = fn(&Saturation, f64) -> f64;
    let curves: [(&str, &str, Curve); 2] = [
        ("(a) potential S(x)", "S(x)", |s, x| s.potential(x)),
        ("(b) derivative s(x)", "s(x)", |s, x| s.s(x)),
    ];
    for (area, (caption, ylabel, f)) in panels.iter().zip(curves) {
        let series: Vec<(f64, Vec<(f64, f64)>)> = sats
            .iter()
            .map(|(a, s)| (*a, xs.iter().map(|&x| (x, f(s, x))).collect()))
            .collect();
        let (lo, hi) = bounds(series.iter().flat_map(|(_, pts)| pts.iter().map(|p| p.1)));
        let mut chart = ChartBuilder::on(area)
            .caption(caption, (FONT, 20))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(-2.0..2.0, lo..hi)
            .map_err(err(path))?;
        chart
            .configure_mesh()
            .x_desc("x [rad]")
            .y_desc(ylabel)
            .y_label_formatter(&tick)
            .label_style((FONT, 15))
            .draw()
            .map_err(err(path))?;
        for (k, (a, pts)) in series.into_iter().enumerate() {
            let dashed = k == 1;
            let colour = if k < 2 { BLACK } else { JOINT_COLOURS[0] };
            let style = colour.stroke_width(2);
            let anno = if dashed {
                chart
                    .draw_series(DashedLineSeries::new(pts, 8, 6, style))
                    .map_err(err(path))?
            } else {
                chart
                    .draw_series(LineSeries::new(pts, style))
                    .map_err(err(path))?
            };
            let label = if k < 2 {
                format!("alpha = {a}")
            } else {
                format!("alpha = {a} (controller)")
            };
            // Legend sample: two segments, touching for solid lines, apart for dashed ones.
            let gap = if dashed { 6 } else { 0 };
            anno.label(label).legend(move |(x, y)| {
                EmptyElement::at((x, y))
                    + PathElement::new(vec![(0, 0), (9, 0)], style)
                    + PathElement::new(vec![(9 + gap, 0), (24, 0)], style)
            });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font((FONT, 15))
            .draw()
            .map_err(err(path))?;
    }
    root.present().map_err(err(path))?;
    Ok(())
}

/// Figs. 2-4: position errors `q - q_d` (top), the same within ±0.02 rad (middle) and the
/// commanded torques (bottom) of one run over `[0, span]` s.
pub fn run(path: &Path, title: &str, trace: &Trace<2>, span: f64) -> anyhow::Result<()> {
    register_font();
    let root = BitMapBackend::new(path, (1000, 1250)).into_drawing_area();
    root.fill(&WHITE).map_err(err(path))?;
    let root = root.titled(title, (FONT, 24)).map_err(err(path))?;
    let samples: Vec<_> = trace
        .samples
        .iter()
        .take_while(|s| s.t <= span + 1e-12)
        .collect();
    let t_end = samples.last().map_or(span, |s| s.t).max(1e-3);
    let (top, rest) = root.split_vertically(400);
    let (middle, bottom) = rest.split_vertically(400);
    let errors: [Vec<(f64, f64)>; 2] =
        [0, 1].map(|j| samples.iter().map(|s| (s.t, s.error()[j])).collect());
    let torques: [Vec<(f64, f64)>; 2] =
        [0, 1].map(|j| samples.iter().map(|s| (s.t, s.tau[j])).collect());
    panel(
        &top,
        path,
        "Position errors",
        "Position error [rad]",
        t_end,
        None,
        &errors,
    )?;
    let zoom = Some((-0.02, 0.02));
    panel(
        &middle,
        path,
        "Position errors, zoomed",
        "Position error [rad]",
        t_end,
        zoom,
        &errors,
    )?;
    panel(
        &bottom,
        path,
        "Input torques",
        "Input torque [N m]",
        t_end,
        None,
        &torques,
    )?;
    root.present().map_err(err(path))?;
    Ok(())
}

fn panel(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    path: &Path,
    caption: &str,
    ylabel: &str,
    t_end: f64,
    y_range: Option<(f64, f64)>,
    series: &[Vec<(f64, f64)>; 2],
) -> anyhow::Result<()> {
    let (lo, hi) =
        y_range.unwrap_or_else(|| bounds(series.iter().flat_map(|s| s.iter().map(|p| p.1))));
    let mut chart = ChartBuilder::on(area)
        .caption(caption, (FONT, 20))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t_end, lo..hi)
        .map_err(err(path))?;
    chart
        .configure_mesh()
        .x_desc("Time [s]")
        .y_desc(ylabel)
        .y_label_formatter(&tick)
        .label_style((FONT, 15))
        .draw()
        .map_err(err(path))?;
    for (j, pts) in series.iter().enumerate() {
        let colour = JOINT_COLOURS[j];
        let style = colour.stroke_width(2);
        // Points outside the y range are left out (the line breaks there) rather than
        // drawn along the border.
        let inside = |p: &&(f64, f64)| p.1 >= lo && p.1 <= hi;
        let mut runs: Vec<Vec<(f64, f64)>> = Vec::new();
        for p in pts {
            match (inside(&p), runs.last_mut()) {
                (false, _) => runs.push(Vec::new()),
                (true, Some(run)) => run.push(*p),
                (true, None) => runs.push(vec![*p]),
            }
        }
        runs.retain(|r| !r.is_empty());
        for (k, run) in runs.into_iter().enumerate() {
            let anno = chart
                .draw_series(LineSeries::new(run, style))
                .map_err(err(path))?;
            if k == 0 {
                anno.label(format!("Link {}", j + 1))
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
            }
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font((FONT, 15))
        .draw()
        .map_err(err(path))?;
    Ok(())
}

/// A tick label with at most 4 decimals, trailing zeros removed, and never "-0".
fn tick(v: &f64) -> String {
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".to_string()
    } else {
        s.to_string()
    }
}

/// Axis range covering all values with a 5 % margin (never empty).
fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
            (l.min(v), h.max(v))
        });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-9);
    (lo - pad, hi + pad)
}

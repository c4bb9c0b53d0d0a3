//! PNG plots of the stage metrics (plotters, bitmap backend). Text is drawn with a TrueType font
//! read at run time (DejaVu Sans from Debian's `fonts-dejavu-core`, or `RPX_EVAL_FONT`); without
//! one the plots are still written, without titles and tick labels.
//!
//! ```no_run
//! rpx_eval::plot::bars(std::path::Path::new("ate.png"), "ATE per clip (cm)", &[("a".into(), 0.4), ("b".into(), 0.7)]).unwrap();
//! ```
use std::path::Path;
use std::sync::OnceLock;

use plotters::prelude::*;

/// Why a plot could not be drawn.
#[derive(Debug, thiserror::Error)]
#[error("plot {path}: {msg}")]
pub struct PlotError {
    pub path: String,
    pub msg: String,
}

const FONT_CANDIDATES: &[&str] = &["/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf", "/usr/share/fonts/TTF/DejaVuSans.ttf"];

/// Register a font once; whether text can be drawn.
pub fn fonts_available() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| {
        let env = std::env::var("RPX_EVAL_FONT").ok();
        for p in env.iter().map(String::as_str).chain(FONT_CANDIDATES.iter().copied()) {
            if let Ok(bytes) = std::fs::read(p) {
                // plotters keeps the font for the process's lifetime.
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

fn err(path: &Path) -> impl Fn(String) -> PlotError + '_ {
    move |msg| PlotError { path: path.display().to_string(), msg }
}

/// A bar chart: one bar per labelled value.
pub fn bars(path: &Path, title: &str, values: &[(String, f64)]) -> Result<(), PlotError> {
    let e = err(path);
    let text = fonts_available();
    let root = BitMapBackend::new(path, (1100, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let top = values.iter().map(|v| v.1).fold(0.0f64, f64::max).max(1e-6) * 1.15;
    // Segments 0..=n: n bars and an empty segment after the last (plotters' segmented range
    // includes its end; a bar needs Exact(i + 1) inside the range).
    let n = values.len().max(1) as i32;
    let mut b = ChartBuilder::on(&root);
    b.margin(15).x_label_area_size(if text { 40 } else { 5 }).y_label_area_size(if text { 55 } else { 5 });
    if text {
        b.caption(title, ("sans-serif", 22));
    }
    let mut chart = b.build_cartesian_2d((0..n).into_segmented(), 0f64..top).map_err(|x| e(x.to_string()))?;
    if text {
        let labels: Vec<String> = values.iter().map(|v| v.0.clone()).collect();
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(n as usize + 1)
            .x_label_formatter(&|x| match x {
                SegmentValue::CenterOf(i) => labels.get(*i as usize).cloned().unwrap_or_default(),
                _ => String::new(),
            })
            .x_label_style(("sans-serif", 11))
            .y_label_style(("sans-serif", 13))
            .draw()
            .map_err(|x| e(x.to_string()))?;
    }
    chart
        .draw_series(values.iter().enumerate().map(|(i, v)| {
            let mut r = Rectangle::new([(SegmentValue::Exact(i as i32), 0.0), (SegmentValue::Exact(i as i32 + 1), v.1)], RGBColor(60, 110, 180).filled());
            r.set_margin(0, 0, 6, 6);
            r
        }))
        .map_err(|x| e(x.to_string()))?;
    root.present().map_err(|x| e(x.to_string()))
}

/// Lines: one series per label, y against the sample number.
pub fn lines(path: &Path, title: &str, x_label: &str, series: &[(String, Vec<f64>)]) -> Result<(), PlotError> {
    let e = err(path);
    let text = fonts_available();
    let root = BitMapBackend::new(path, (900, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let xmax = series.iter().map(|s| s.1.len()).max().unwrap_or(1).max(2) as f64;
    let ymax = series.iter().flat_map(|s| s.1.iter().copied()).fold(0.0f64, f64::max).max(1e-6) * 1.1;
    let mut b = ChartBuilder::on(&root);
    b.margin(15).x_label_area_size(if text { 40 } else { 5 }).y_label_area_size(if text { 55 } else { 5 });
    if text {
        b.caption(title, ("sans-serif", 22));
    }
    let mut chart = b.build_cartesian_2d(0f64..xmax, 0f64..ymax).map_err(|x| e(x.to_string()))?;
    if text {
        chart.configure_mesh().x_desc(x_label).label_style(("sans-serif", 13)).draw().map_err(|x| e(x.to_string()))?;
    }
    for (i, (name, ys)) in series.iter().enumerate() {
        let c = Palette99::pick(i).to_rgba();
        let s = chart.draw_series(LineSeries::new(ys.iter().enumerate().map(|(x, y)| (x as f64, *y)), c.stroke_width(2))).map_err(|x| e(x.to_string()))?;
        if text {
            s.label(name.clone()).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
        }
    }
    if text && !series.is_empty() {
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).label_font(("sans-serif", 12)).draw().map_err(|x| e(x.to_string()))?;
    }
    root.present().map_err(|x| e(x.to_string()))
}

/// Mean ± standard deviation against x: a line through the means with an error bar at each
/// point (e.g. success rate against Z, over tasks). `points`: (x, mean, std).
pub fn mean_std_line(path: &Path, title: &str, x_label: &str, y_label: &str, points: &[(f64, f64, f64)], y_max: Option<f64>) -> Result<(), PlotError> {
    let e = err(path);
    let text = fonts_available();
    let root = BitMapBackend::new(path, (900, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let xmin = points.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
    let xmax = points.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
    let (xmin, xmax) = if xmin.is_finite() && xmax > xmin { (xmin, xmax) } else { (0.0, 1.0) };
    let pad = (xmax - xmin) * 0.05;
    let ytop = y_max.unwrap_or_else(|| points.iter().map(|p| p.1 + p.2).fold(0.0f64, f64::max).max(1e-6) * 1.1);
    let mut b = ChartBuilder::on(&root);
    b.margin(15).x_label_area_size(if text { 40 } else { 5 }).y_label_area_size(if text { 55 } else { 5 });
    if text {
        b.caption(title, ("sans-serif", 22));
    }
    let mut chart = b.build_cartesian_2d((xmin - pad)..(xmax + pad), 0f64..ytop).map_err(|x| e(x.to_string()))?;
    if text {
        chart.configure_mesh().x_desc(x_label).y_desc(y_label).label_style(("sans-serif", 13)).draw().map_err(|x| e(x.to_string()))?;
    }
    let c = RGBColor(60, 110, 180);
    chart.draw_series(LineSeries::new(points.iter().map(|p| (p.0, p.1)), c.stroke_width(2))).map_err(|x| e(x.to_string()))?;
    chart.draw_series(points.iter().map(|p| Circle::new((p.0, p.1), 4, c.filled()))).map_err(|x| e(x.to_string()))?;
    // Error bars as paths (plotters' ErrorBar needs its `errorbar` feature): the bar and its caps.
    let cap = (xmax - xmin).max(1e-9) * 0.01;
    for p in points {
        let (lo, hi) = ((p.1 - p.2).max(0.0), (p.1 + p.2).min(ytop));
        let paths = [vec![(p.0, lo), (p.0, hi)], vec![(p.0 - cap, lo), (p.0 + cap, lo)], vec![(p.0 - cap, hi), (p.0 + cap, hi)]];
        chart.draw_series(paths.into_iter().map(|v| PathElement::new(v, c.stroke_width(2)))).map_err(|x| e(x.to_string()))?;
    }
    root.present().map_err(|x| e(x.to_string()))
}

//! The report's figures, each drawn once into SVG (for the page, inline) and once
//! into PNG (for slides and papers), from the same code.
//!
//! Every figure keeps its legend in a column of its own beside the plot, so no
//! key covers data; a model has one colour in every figure ([`model_color`]);
//! measured points are black; curves are drawn only over the spans a sweep
//! measured ([`spans`]), broken where it could not look (the source's cone).

mod colour;
mod convergence;
mod curves;
mod dots;
mod hemisphere;
mod maps;
mod params;
mod polar;

use std::path::Path;

use anyhow::{Result, anyhow};
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

pub use colour::{Albedo, Goniocolour, OrientationDifference, Spectra, incidence_color, key_geometries};
pub use convergence::{ConvergencePlot, Trace};
pub use curves::Curves;
pub use dots::{Metrics, Ranking};
pub use hemisphere::{Hemisphere, Lobe, Slice, half_difference};
pub use maps::{Residuals, Swatches};
pub use params::ParamsVsPsi;
pub use polar::Polar;

/// A drawn figure.
pub struct Figure {
    /// File stem (`curves-psi0-linear`, …).
    pub name: String,
    /// Caption.
    pub title: String,
    /// The SVG text, as written to `<name>.svg`.
    pub svg: String,
}

/// Something that can draw itself on any plotters backend.
pub trait Plot {
    /// Pixel size of the figure.
    fn size(&self) -> (u32, u32) {
        SIZE
    }
    /// Draws on `root`.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>;
}

pub(crate) fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// Registers the embedded font once, so text renders on a machine without fonts.
fn fonts() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, epaint_default_fonts::UBUNTU_LIGHT);
    });
}

/// A compact tick label: plain for ordinary magnitudes, `1e-5` style otherwise.
pub(crate) fn tick(v: &f64) -> String {
    let a = v.abs();
    if a == 0.0 || (1e-3..1e4).contains(&a) {
        let t = format!("{v:.3}");
        t.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        format!("{v:.0e}")
    }
}

/// The label of the row whose one-unit slot, counted from the top, is centred
/// at `y`; empty elsewhere, so only the centre ticks are labelled.
pub(crate) fn slot_label<S: AsRef<str>>(y: f64, labels: &[S]) -> String {
    let slot = labels.len() as f64 - y;
    let i = slot.floor();
    if (slot - i - 0.5).abs() < 0.2 && i >= 0.0 && (i as usize) < labels.len() {
        labels[i as usize].as_ref().to_string()
    } else {
        String::new()
    }
}

/// Fills `root` white and puts `title` across its top; returns the area below.
pub fn titled<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
) -> Result<DrawingArea<DB, Shift>, String> {
    root.fill(&WHITE).map_err(err)?;
    root.titled(title, ("sans-serif", 20)).map_err(err)
}

/// Default pixel size of a plot.
pub const SIZE: (u32, u32) = (900, 560);
/// Width of the legend column beside each plot, pixels.
pub const LEGEND_WIDTH: u32 = 240;

/// Colours of the models, Okabe–Ito's (safe for colour-blind readers) without its
/// black and yellow, then five more, one per model of
/// [`crate::brdf::models::MODELS`] and [`crate::brdf::models::CLOTH_MODELS`] in
/// their order. Black is kept for measurements.
pub const PALETTE: [RGBColor; 12] = [
    RGBColor(120, 120, 120),
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(86, 180, 233),
    RGBColor(230, 159, 0),
    RGBColor(140, 86, 75),
    RGBColor(188, 189, 34),
    RGBColor(150, 30, 60),
    RGBColor(40, 40, 140),
    RGBColor(0, 110, 110),
];

/// The colour of measured points.
pub const MEASURED: RGBColor = BLACK;
/// The shade of what was not measured (occluded cones, empty cells).
pub const UNMEASURED: RGBColor = RGBColor(225, 225, 225);

/// The colour model `name` has in every figure of a report.
pub fn model_color(name: &str) -> RGBColor {
    let all = crate::brdf::models::MODELS
        .iter()
        .chain(crate::brdf::models::CLOTH_MODELS.iter());
    let i = all.clone().position(|m| m.name() == name).unwrap_or(0);
    PALETTE[i % PALETTE.len()]
}

/// How a legend entry is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Key {
    /// A line of this colour and width, dashed (dash, gap in pixels) or solid.
    Line(RGBColor, u32, Option<(u32, u32)>),
    /// A filled marker.
    Dot(RGBColor),
    /// A filled square (a shaded region).
    Square(RGBColor),
}

/// One line of a legend.
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    /// What it names.
    pub label: String,
    /// How it is drawn.
    pub key: Key,
}

impl Entry {
    /// An entry.
    pub fn new(label: impl Into<String>, key: Key) -> Entry {
        Entry {
            label: label.into(),
            key,
        }
    }
}

/// Splits a legend column off the right of `root`, draws `entries` in it from
/// the top, and returns the rest for the plot.
pub fn with_legend<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    entries: &[Entry],
) -> Result<DrawingArea<DB, Shift>, String> {
    let (w, _) = root.dim_in_pixel();
    let (plot, side) = root.split_horizontally(w.saturating_sub(LEGEND_WIDTH));
    legend(&side, entries, 30)?;
    Ok(plot)
}

/// [`with_legend`] with a colour bar under the entries: `bar` (label, colour) from
/// the top, each `step` pixels high, under an optional `title`.
pub fn with_colour_bar<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    entries: &[Entry],
    title: Option<&str>,
    bar: &[(String, RGBColor)],
    step: i32,
) -> Result<DrawingArea<DB, Shift>, String> {
    let (w, _) = root.dim_in_pixel();
    let (plot, side) = root.split_horizontally(w.saturating_sub(LEGEND_WIDTH));
    legend(&side, entries, 30)?;
    let mut top = 40 + 22 * entries.len() as i32;
    let font = ("sans-serif", 12).into_font().color(&BLACK);
    if let Some(t) = title {
        side.draw(&Text::new(t.to_string(), (14, top), font.clone()))
            .map_err(err)?;
        top += 18;
    }
    for (i, (label, c)) in bar.iter().enumerate() {
        let y = top + step * i as i32;
        side.draw(&Rectangle::new([(14, y), (40, y + step)], c.filled()))
            .map_err(err)?;
        if !label.is_empty() {
            side.draw(&Text::new(label.clone(), (46, y + step / 2 - 6), font.clone()))
                .map_err(err)?;
        }
    }
    Ok(plot)
}

/// Draws `entries` down `area`, the first `top` pixels from its top.
pub fn legend<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, entries: &[Entry], top: i32) -> Result<(), String> {
    let font = ("sans-serif", 14).into_font().color(&BLACK);
    for (i, e) in entries.iter().enumerate() {
        let y = top + 22 * i as i32;
        match e.key {
            Key::Line(c, w, None) => {
                area.draw(&PathElement::new(vec![(8, y), (36, y)], c.stroke_width(w)))
                    .map_err(err)?;
            }
            Key::Line(c, w, Some((dash, gap))) => {
                area.draw(&DashedPathElement::new(
                    vec![(8, y), (36, y)],
                    dash as i32,
                    gap as i32,
                    c.stroke_width(w),
                ))
                .map_err(err)?;
            }
            Key::Dot(c) => area.draw(&Circle::new((22, y), 4, c.filled())).map_err(err)?,
            Key::Square(c) => area
                .draw(&Rectangle::new([(14, y - 7), (30, y + 7)], c.filled()))
                .map_err(err)?,
        }
        area.draw(&Text::new(e.label.clone(), (44, y - 8), font.clone()))
            .map_err(err)?;
    }
    Ok(())
}

/// A logarithmic axis range snapped out to 1, 2 or 5 × 10^k at each end, and
/// holding at least one power of ten, so that it always carries a labelled tick.
pub fn decades(lo: f64, hi: f64) -> std::ops::Range<f64> {
    let lo = if lo > 0.0 && lo.is_finite() { lo } else { 1e-6 };
    let hi = if hi > lo && hi.is_finite() { hi } else { lo * 10.0 };
    let round = |v: f64, up: bool| {
        let k = 10f64.powf(v.log10().floor());
        let steps = [1.0, 2.0, 5.0, 10.0].map(|m| m * k);
        let pick = if up {
            steps.into_iter().find(|s| *s >= v * (1.0 - 1e-12))
        } else {
            steps.into_iter().rev().find(|s| *s <= v * (1.0 + 1e-12))
        };
        pick.unwrap_or(k)
    };
    let (mut a, b) = (round(lo, false), round(hi, true));
    let decade = 10f64.powf(b.log10().floor());
    if decade < a * (1.0 - 1e-12) {
        a = 10f64.powf(a.log10().floor());
    }
    a..b
}

/// The spans of the viewing angle a sweep covered: the sorted `views` split
/// wherever two neighbours lie more than 2.5 times their median spacing apart
/// (an occluded cone, a region left out), so a curve is drawn only where the
/// data can judge it.
pub fn spans(views: &[f64]) -> Vec<(f64, f64)> {
    let mut v: Vec<f64> = views.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    v.dedup();
    if v.is_empty() {
        return Vec::new();
    }
    let mut gaps: Vec<f64> = v.windows(2).map(|w| w[1] - w[0]).collect();
    gaps.sort_by(f64::total_cmp);
    let limit = gaps.get(gaps.len() / 2).map_or(f64::INFINITY, |m| 2.5 * m);
    let mut out = vec![(v[0], v[0])];
    for w in v.windows(2) {
        if w[1] - w[0] > limit {
            out.push((w[1], w[1]));
        } else if let Some(last) = out.last_mut() {
            last.1 = w[1];
        }
    }
    out
}

/// Points every `step` across `span`, both ends included.
pub fn across(span: (f64, f64), step: f64) -> Vec<f64> {
    let n = ((span.1 - span.0) / step).ceil().max(1.0) as usize;
    (0..=n)
        .map(|i| span.0 + (span.1 - span.0) * i as f64 / n as f64)
        .collect()
}

/// Draws `plot` into `dir/<name>.svg` and `dir/<name>.png` and returns it.
pub fn render(plot: &impl Plot, dir: &Path, name: &str, title: &str) -> Result<Figure> {
    fonts();
    let size = plot.size();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        plot.draw(&root).map_err(|e| anyhow!("{name}: {e}"))?;
        root.present().map_err(|e| anyhow!("{name}: {e}"))?;
    }
    let png = dir.join(format!("{name}.png"));
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        plot.draw(&root).map_err(|e| anyhow!("{name}: {e}"))?;
        root.present().map_err(|e| anyhow!("{}: {e}", png.display()))?;
    }
    // plotters-svg names an embedded raster's type `data:png`, which browsers
    // do not show; the MIME type is image/png.
    let svg = svg.replace("href=\"data:png;base64,", "href=\"data:image/png;base64,");
    let path = dir.join(format!("{name}.svg"));
    std::fs::write(&path, &svg).map_err(crate::session::io_err(&path))?;
    Ok(Figure {
        name: name.to_string(),
        title: title.to_string(),
        svg,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_model_has_its_own_colour_and_none_is_the_measurements_black() {
        let all: Vec<&str> = crate::brdf::models::MODELS
            .iter()
            .chain(crate::brdf::models::CLOTH_MODELS.iter())
            .map(|m| m.name())
            .collect();
        let colours: Vec<RGBColor> = all.iter().map(|n| model_color(n)).collect();
        for (i, c) in colours.iter().enumerate() {
            assert_ne!(*c, MEASURED, "{}", all[i]);
            assert!(!colours[..i].contains(c), "{} shares a colour", all[i]);
        }
    }

    #[test]
    fn spans_break_at_the_occluded_cone_and_decades_always_hold_a_tick() {
        let views: Vec<f64> = (-40..=40)
            .map(|i| f64::from(i) * 2.0)
            .filter(|v| (v + 30.0).abs() >= 5.0)
            .collect();
        assert_eq!(spans(&views), vec![(-80.0, -36.0), (-24.0, 80.0)]);
        assert_eq!(spans(&[]), vec![]);
        assert_eq!(decades(0.012, 0.018), 0.01..0.02);
        assert_eq!(decades(0.02, 3.0), 0.02..5.0);
        assert_eq!(decades(0.03, 0.07), 0.02..0.1);
        assert_eq!(decades(0.025, 0.035), 0.01..0.05);
        assert_eq!(decades(0.3, 0.7), 0.2..1.0);
        let a = across((-24.0, -10.0), 0.5);
        assert_eq!((a[0], *a.last().unwrap(), a.len()), (-24.0, -10.0, 29));
    }
}

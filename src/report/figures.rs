//! The report's figures, each drawn once into SVG (for the page, inline) and once
//! into PNG (for slides and papers), from the same code.

use std::path::Path;

use anyhow::{Result, anyhow};
use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;

use super::data::{FitRecord, SessionData};
use crate::units::sample_directions;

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
    /// Draws on `root`.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>;
}

fn err<E: std::fmt::Display>(e: E) -> String {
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
fn tick(v: &f64) -> String {
    let a = v.abs();
    if a == 0.0 || (1e-3..1e4).contains(&a) {
        let t = format!("{v:.3}");
        t.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        format!("{v:.0e}")
    }
}

/// The label of the bar or row whose one-unit slot, counted from the top, is centred
/// at `y`; empty elsewhere, so only the centre ticks are labelled.
fn slot_label<S: AsRef<str>>(y: f64, labels: &[S]) -> String {
    let slot = labels.len() as f64 - y;
    let i = slot.floor();
    if (slot - i - 0.5).abs() < 0.2 && i >= 0.0 && (i as usize) < labels.len() {
        labels[i as usize].as_ref().to_string()
    } else {
        String::new()
    }
}

/// The series legend every plot uses.
fn legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
) -> Result<(), String> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(err)
}

/// Pixel size of every plot.
pub const SIZE: (u32, u32) = (900, 560);

/// Draws `plot` into `dir/<name>.svg` and `dir/<name>.png` and returns it.
pub fn render(plot: &impl Plot, dir: &Path, name: &str, title: &str) -> Result<Figure> {
    fonts();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        plot.draw(&root).map_err(|e| anyhow!("{name}: {e}"))?;
        root.present().map_err(|e| anyhow!("{name}: {e}"))?;
    }
    let png = dir.join(format!("{name}.png"));
    {
        let root = BitMapBackend::new(&png, SIZE).into_drawing_area();
        plot.draw(&root).map_err(|e| anyhow!("{name}: {e}"))?;
        root.present().map_err(|e| anyhow!("{}: {e}", png.display()))?;
    }
    let path = dir.join(format!("{name}.svg"));
    std::fs::write(&path, &svg).map_err(crate::session::io_err(&path))?;
    Ok(Figure {
        name: name.to_string(),
        title: title.to_string(),
        svg,
    })
}

/// Ten distinguishable colours: Okabe–Ito (safe for colour-blind readers), then two
/// more so that every model has its own.
pub const PALETTE: [RGBColor; 10] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(120, 120, 120),
    RGBColor(0, 0, 0),
    RGBColor(140, 86, 75),
    RGBColor(188, 189, 34),
];

/// f_r in the plane of incidence at one orientation: measured points with their
/// uncertainty and model curves; every incidence (coloured by incidence) or one
/// (coloured by model).
pub struct Curves<'a> {
    /// The session.
    pub data: &'a SessionData,
    /// Orientation ψ, degrees.
    pub orientation: f64,
    /// One incidence, or every one.
    pub incidence: Option<f64>,
    /// Logarithmic f_r axis.
    pub log: bool,
    /// The models drawn (joint fits).
    pub models: Vec<&'a FitRecord>,
}

impl Curves<'_> {
    fn body<DB: DrawingBackend, Y>(&self, root: &DrawingArea<DB, Shift>, y: Y) -> Result<(), String>
    where
        Y: AsRangedCoord<Value = f64>,
        Y::CoordDescType: ValueFormatter<f64>,
    {
        root.fill(&WHITE).map_err(err)?;
        let scale = if self.log { "log" } else { "linear" };
        let at = self
            .incidence
            .map_or(String::new(), |i| format!(", θi {:.0}°", i + 0.0));
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!(
                    "ψ {:.0}°{at}: f_r in the plane of incidence ({scale})",
                    self.orientation
                ),
                ("sans-serif", 22),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(-90f64..90f64, y)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("viewing angle θv (°); negative: retro side")
            .y_desc("f_r (1/sr)")
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(err)?;
        let points: Vec<_> = self
            .data
            .points
            .iter()
            .filter(|p| p.orientation == self.orientation && p.fr > 0.0)
            .collect();
        let single = self.incidence.is_some();
        let incidences = self.incidence.map_or_else(|| self.data.incidences(), |i| vec![i]);
        for (k, inc) in incidences.iter().enumerate() {
            let color = if single { BLACK } else { PALETTE[k % PALETTE.len()] };
            let mine: Vec<_> = points.iter().filter(|p| p.inc.round() == *inc).collect();
            chart
                .draw_series(mine.iter().map(|p| {
                    let u = p.fr * p.u_rel.max(0.0);
                    ErrorBar::new_vertical(p.rcv, (p.fr - u).max(p.fr * 0.5), p.fr, p.fr + u, color.filled(), 4)
                }))
                .map_err(err)?;
            chart
                .draw_series(mine.iter().map(|p| Circle::new((p.rcv, p.fr), 3, color.filled())))
                .map_err(err)?
                .label(format!("measured θi {:.0}°", inc + 0.0))
                .legend(move |(x, y)| Circle::new((x + 10, y), 3, color.filled()));
            for (j, f) in self.models.iter().enumerate() {
                let curve: Vec<(f64, f64)> = (-170..=170)
                    .map(|i| f64::from(i) * 0.5)
                    .filter(|v| (inc + v).abs() >= 5.0)
                    .map(|v| {
                        let (l, d) = sample_directions(*inc, v, 0.0, self.orientation);
                        (v, f.model.eval(&f.params, l, d))
                    })
                    .filter(|(_, y)| *y > 0.0)
                    .collect();
                // One incidence: a colour per model; every incidence: the incidence's colour,
                // the first model bold.
                let (line, key) = if single {
                    let c = PALETTE[j % PALETTE.len()];
                    (c.stroke_width(2), c.stroke_width(2))
                } else {
                    (
                        color.stroke_width(2 - j.min(1) as u32),
                        BLACK.stroke_width(2 - j.min(1) as u32),
                    )
                };
                let series = chart.draw_series(LineSeries::new(curve, line)).map_err(err)?;
                if k == 0 {
                    series
                        .label(f.model.name())
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], key));
                }
            }
        }
        legend(&mut chart)
    }
}

impl Plot for Curves<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let values: Vec<f64> = self
            .data
            .points
            .iter()
            .filter(|p| p.orientation == self.orientation && p.fr > 0.0)
            .filter(|p| self.incidence.is_none_or(|i| p.inc.round() == i))
            .map(|p| p.fr)
            .collect();
        let hi = values.iter().copied().fold(0.0, f64::max).max(1e-3);
        if self.log {
            let lo = values.iter().copied().fold(f64::INFINITY, f64::min).min(hi) / 2.0;
            self.body(root, (lo..hi * 2.0).log_scale())
        } else {
            self.body(root, 0.0..hi * 1.15)
        }
    }
}

/// The objective of every joint fit, as bars on a log axis, best at the top.
pub struct Ranking<'a> {
    /// The fits, best first.
    pub fits: Vec<&'a FitRecord>,
    /// Which group they are.
    pub group: String,
}

impl Plot for Ranking<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(err)?;
        let logs: Vec<f64> = self.fits.iter().map(|f| f.log.max(1e-300)).collect();
        let lo = logs.iter().copied().fold(f64::INFINITY, f64::min) / 3.0;
        let hi = logs.iter().copied().fold(0.0, f64::max) * 3.0;
        let n = self.fits.len();
        let names: Vec<&str> = self.fits.iter().map(|f| f.model.name()).collect();
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!("model ranking ({}): objective, lower is better", self.group),
                ("sans-serif", 22),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(120)
            .build_cartesian_2d((lo..hi).log_scale(), 0f64..n as f64)
            .map_err(err)?;
        chart
            .configure_mesh()
            .y_labels(2 * n.max(1) + 1)
            .y_label_formatter(&|y| slot_label(*y, &names))
            .x_desc("Löw's log metric on cosine-weighted values")
            .x_label_formatter(&tick)
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(err)?;
        chart
            .draw_series(self.fits.iter().enumerate().map(|(i, f)| {
                let top = n as f64 - i as f64;
                Rectangle::new(
                    [(lo, top - 0.8), (f.log.max(lo), top - 0.2)],
                    PALETTE[i % PALETTE.len()].filled(),
                )
            }))
            .map_err(err)?;
        Ok(())
    }
}

/// Best cost per generation of each model's GA (the best restart).
pub struct ConvergencePlot<'a> {
    /// The curves: (model, best per generation).
    pub curves: Vec<(&'a str, &'a [f64])>,
    /// Which group they are.
    pub group: String,
}

impl Plot for ConvergencePlot<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(err)?;
        let all = self
            .curves
            .iter()
            .flat_map(|c| c.1.iter().copied())
            .filter(|v| *v > 0.0);
        let (lo, hi) = all.fold((f64::INFINITY, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
        let (lo, hi) = if lo < hi { (lo / 2.0, hi * 2.0) } else { (1e-9, 1.0) };
        let gens = self.curves.iter().map(|c| c.1.len()).max().unwrap_or(1).max(2);
        let mut chart = ChartBuilder::on(root)
            .caption(format!("GA convergence ({})", self.group), ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(80)
            .build_cartesian_2d(0f64..(gens - 1) as f64, (lo..hi).log_scale())
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("generation")
            .y_desc("best objective")
            .y_label_formatter(&tick)
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(err)?;
        for (i, (model, best)) in self.curves.iter().enumerate() {
            let color = PALETTE[i % PALETTE.len()];
            chart
                .draw_series(LineSeries::new(
                    best.iter()
                        .enumerate()
                        .filter(|(_, v)| **v > 0.0)
                        .map(|(g, v)| (g as f64, *v)),
                    color.stroke_width(2),
                ))
                .map_err(err)?
                .label(*model)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        }
        legend(&mut chart)
    }
}

/// f_r in polar form at one incidence: the radius is f_r, the angle the signed
/// viewing angle from the normal (retro side left), every orientation.
pub struct Polar<'a> {
    /// The session.
    pub data: &'a SessionData,
    /// Incidence, degrees.
    pub incidence: f64,
    /// The model drawn (the joint silk-ward, when fitted).
    pub model: Option<&'a FitRecord>,
}

impl Plot for Polar<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(err)?;
        let mine: Vec<_> = self
            .data
            .points
            .iter()
            .filter(|p| p.inc.round() == self.incidence && p.fr > 0.0)
            .collect();
        let r = mine.iter().map(|p| p.fr).fold(1e-3, f64::max) * 1.1;
        let at = |v: f64, f: f64| (f * v.to_radians().sin(), f * v.to_radians().cos());
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!(
                    "θi {:.0}°: f_r (radius, 1/sr) against the viewing angle",
                    self.incidence + 0.0
                ),
                ("sans-serif", 22),
            )
            .margin(12)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(-r * 1.6..r * 1.6, 0.0..r)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("retro side (−)    f_r sin θv    specular side (+)")
            .y_desc("f_r cos θv")
            .x_label_formatter(&|v| tick(&v.abs()))
            .y_label_formatter(&tick)
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(err)?;
        for ring in 1..=4 {
            let f = r * f64::from(ring) / 4.0;
            let arc: Vec<(f64, f64)> = (-90..=90).map(|v| at(f64::from(v), f)).collect();
            chart
                .draw_series(LineSeries::new(arc, RGBColor(220, 220, 220)))
                .map_err(err)?;
        }
        let source = at(-self.incidence, r);
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(0.0, 0.0), source],
                RGBColor(230, 159, 0).stroke_width(2),
            )))
            .map_err(err)?
            .label("to the source")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RGBColor(230, 159, 0).stroke_width(2)));
        for (k, o) in self.data.orientations().iter().enumerate() {
            let color = PALETTE[k % PALETTE.len()];
            chart
                .draw_series(
                    mine.iter()
                        .filter(|p| p.orientation == *o)
                        .map(|p| Circle::new(at(p.rcv, p.fr), 3, color.filled())),
                )
                .map_err(err)?
                .label(format!("measured ψ {o:.0}°"))
                .legend(move |(x, y)| Circle::new((x + 10, y), 3, color.filled()));
            if let Some(f) = self.model {
                let curve: Vec<(f64, f64)> = (-178..=178)
                    .map(|i| f64::from(i) * 0.5)
                    .filter(|v| (self.incidence + v).abs() >= 5.0)
                    .map(|v| {
                        let (l, d) = sample_directions(self.incidence, v, 0.0, *o);
                        at(v, f.model.eval(&f.params, l, d))
                    })
                    .collect();
                chart
                    .draw_series(LineSeries::new(curve, color.stroke_width(2)))
                    .map_err(err)?;
            }
        }
        legend(&mut chart)
    }
}

/// How a metric is read off a fit.
type Metric = fn(&FitRecord) -> f64;

/// Every metric of one group's fits, a bar chart each (log axes), best first.
pub struct Metrics<'a> {
    /// The fits, best first.
    pub fits: Vec<&'a FitRecord>,
    /// Which group they are.
    pub group: String,
}

impl Plot for Metrics<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(err)?;
        let root = root
            .titled(
                &format!("metrics of the {} fits (lower is better)", self.group),
                ("sans-serif", 22),
            )
            .map_err(err)?;
        let metrics: [(&str, Metric); 4] = [
            ("log metric (objective)", |f| f.log),
            ("RMS, cosine-weighted (1/sr)", |f| f.rms_cos),
            ("RMS of cube roots", |f| f.rms_cbrt),
            ("largest error (1/sr)", |f| f.max_err),
        ];
        let n = self.fits.len();
        let names: Vec<&str> = self.fits.iter().map(|f| f.model.name()).collect();
        for (area, (title, value)) in root.split_evenly((2, 2)).iter().zip(metrics) {
            let vals: Vec<f64> = self.fits.iter().map(|f| value(f).max(1e-300)).collect();
            let lo = vals.iter().copied().fold(f64::INFINITY, f64::min) / 3.0;
            let hi = vals.iter().copied().fold(0.0, f64::max) * 3.0;
            let mut chart = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 15))
                .margin(8)
                .x_label_area_size(25)
                .y_label_area_size(95)
                .build_cartesian_2d((lo..hi).log_scale(), 0f64..n.max(1) as f64)
                .map_err(err)?;
            chart
                .configure_mesh()
                .disable_y_mesh()
                .y_labels(2 * n.max(1) + 1)
                .y_label_formatter(&|y| slot_label(*y, &names))
                .x_labels(4)
                .x_label_formatter(&tick)
                .label_style(("sans-serif", 11))
                .draw()
                .map_err(err)?;
            chart
                .draw_series(vals.iter().enumerate().map(|(i, v)| {
                    let top = n as f64 - i as f64;
                    Rectangle::new(
                        [(lo, top - 0.8), (v.max(lo), top - 0.2)],
                        PALETTE[i % PALETTE.len()].filled(),
                    )
                }))
                .map_err(err)?;
        }
        Ok(())
    }
}

/// Relative residual (model − measured)/measured of one joint fit at every measured
/// geometry: a row per orientation and incidence, a column per viewing angle.
pub struct Residuals<'a> {
    /// The session.
    pub data: &'a SessionData,
    /// The fit.
    pub fit: &'a FitRecord,
}

impl Plot for Residuals<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let f = self.fit;
        let caption = format!(
            "{}: (model − measured) / measured; blue under, red over, ±20 % full scale",
            f.model.name()
        );
        geometry_map(root, self.data, &caption, |p| {
            if p.fr <= 0.0 {
                return None;
            }
            let model = crate::brdf::models::eval_deg(f.model, &f.params, p.geometry);
            let rel = ((model - p.fr) / p.fr / 0.2).clamp(-1.0, 1.0);
            // Diverging: white at 0, blue below, red above.
            let t = rel.abs();
            let shade = |full: u8| (255.0 - t * (255.0 - f64::from(full))) as u8;
            Some(if rel < 0.0 {
                RGBColor(shade(33), shade(102), shade(172))
            } else {
                RGBColor(shade(178), shade(24), shade(43))
            })
        })
    }
}

/// A map with a row per orientation and incidence and a cell per measured viewing
/// angle, each cell coloured by `cell` (None leaves it blank).
fn geometry_map<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    data: &SessionData,
    caption: &str,
    cell: impl Fn(&super::data::Point) -> Option<RGBColor>,
) -> Result<(), String> {
    root.fill(&WHITE).map_err(err)?;
    let rows: Vec<(f64, f64)> = data
        .orientations()
        .into_iter()
        .flat_map(|o| data.incidences().into_iter().map(move |i| (o, i)))
        .collect();
    let labels: Vec<String> = rows
        .iter()
        .map(|(o, i)| format!("ψ {o:.0}° θi {:.0}°", i + 0.0))
        .collect();
    let n = rows.len().max(1);
    let mut chart = ChartBuilder::on(root)
        .caption(caption, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(110)
        .build_cartesian_2d(-90f64..90f64, 0f64..n as f64)
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .y_labels(2 * n + 1)
        .y_label_formatter(&|y| slot_label(*y, &labels))
        .x_desc("viewing angle θv (°)")
        .x_label_formatter(&tick)
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(err)?;
    let cells = data.points.iter().filter_map(|p| {
        let row = rows
            .iter()
            .position(|(o, i)| *o == p.orientation && *i == p.inc.round())?;
        let top = n as f64 - row as f64;
        Some(Rectangle::new(
            [(p.rcv - 1.0, top - 0.9), (p.rcv + 1.0, top - 0.1)],
            cell(p)?.filled(),
        ))
    });
    chart.draw_series(cells).map_err(err)?;
    Ok(())
}

/// The sample's colour (sRGB under D65) at every measured geometry: a row per
/// orientation and incidence, a cell per viewing angle.
pub struct Swatches<'a> {
    /// The session.
    pub data: &'a SessionData,
    /// The white of the session's colorimetry (Y = 100).
    pub white: [f64; 3],
}

impl Plot for Swatches<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        // Exposed so the brightest point is white: radiance factors above 1 would clip.
        let brightest = self
            .data
            .points
            .iter()
            .map(|p| p.xyz[1])
            .filter(|y| y.is_finite())
            .fold(1e-9, f64::max);
        let caption = "colour at each geometry (sRGB, D65; the brightest point is white)";
        geometry_map(root, self.data, caption, |p| {
            let (xr, zr) = super::render::chromaticity(std::slice::from_ref(p), self.white);
            let [r, g, b] = super::render::srgb(p.xyz[1] / brightest, xr, zr);
            Some(RGBColor(r, g, b))
        })
    }
}

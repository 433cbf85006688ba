//! Maps of every measured geometry — a row per orientation and incidence, a
//! cell per viewing angle — for the residuals of a fit and the sample's colour.
//! Grey is what was not measured; flagged rows are outlined.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{Entry, Key, Plot, UNMEASURED, err, slot_label, tick, titled, with_colour_bar, with_legend};
use crate::report::data::{FitRecord, Point, SessionData};

/// Full scale of the residual colours: ±20 %.
pub const FULL_SCALE: f64 = 0.2;

/// The diverging colour of a relative residual: white at 0, blue under, red over,
/// saturated at ±[`FULL_SCALE`].
pub fn diverging(rel: f64) -> RGBColor {
    let t = (rel / FULL_SCALE).clamp(-1.0, 1.0);
    let shade = |full: u8| (255.0 - t.abs() * (255.0 - f64::from(full))).round() as u8;
    if t < 0.0 {
        RGBColor(shade(33), shade(102), shade(172))
    } else {
        RGBColor(shade(178), shade(24), shade(43))
    }
}

/// The cell of a point whose f_r is not positive.
const NON_POSITIVE: RGBColor = RGBColor(90, 90, 90);

/// What a cell shows.
pub enum Cell {
    /// A colour.
    Colour(RGBColor),
    /// A colour with a mark (clipped, out of range).
    Marked(RGBColor),
}

/// The map itself, on `area`: the grid grey where nothing was measured.
fn geometry_map<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    data: &SessionData,
    cell: impl Fn(&Point) -> Option<Cell>,
) -> Result<(), String> {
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
    let mut chart = ChartBuilder::on(area)
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(110)
        .build_cartesian_2d(-90f64..90f64, 0f64..n as f64)
        .map_err(err)?;
    chart.plotting_area().fill(&UNMEASURED).map_err(err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .y_labels(2 * n + 1)
        .y_label_formatter(&|y| slot_label(*y, &labels))
        .x_desc("viewing angle θv (°), − retro side")
        .x_label_formatter(&tick)
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(err)?;
    for p in &data.points {
        let Some(row) = rows
            .iter()
            .position(|(o, i)| *o == p.orientation && *i == p.inc.round())
        else {
            continue;
        };
        let top = n as f64 - row as f64;
        let rect = [(p.rcv - 1.0, top - 0.9), (p.rcv + 1.0, top - 0.1)];
        let (colour, marked) = match cell(p) {
            Some(Cell::Colour(c)) => (c, false),
            Some(Cell::Marked(c)) => (c, true),
            None => continue,
        };
        chart
            .draw_series(std::iter::once(Rectangle::new(rect, colour.filled())))
            .map_err(err)?;
        if marked {
            let mid = ((rect[0].0 + rect[1].0) / 2.0, (rect[0].1 + rect[1].1) / 2.0);
            chart
                .draw_series(std::iter::once(Circle::new(mid, 1, BLACK.filled())))
                .map_err(err)?;
        }
        if p.flagged {
            chart
                .draw_series(std::iter::once(Rectangle::new(rect, BLACK.stroke_width(1))))
                .map_err(err)?;
        }
    }
    Ok(())
}

/// Relative residual (model − measured)/measured of one fit at every measured geometry.
pub struct Residuals<'a> {
    /// The session.
    pub data: &'a SessionData,
    /// The fit.
    pub fit: &'a FitRecord,
}

impl Plot for Residuals<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(err)?;
        let f = self.fit;
        let root = root
            .titled(
                &format!("{}: (model − measured) / measured at each geometry", f.model.name()),
                ("sans-serif", 20),
            )
            .map_err(err)?;
        let cell = |p: &Point| {
            if p.fr.is_nan() || p.fr <= 0.0 {
                return Some(Cell::Colour(NON_POSITIVE));
            }
            let model = crate::brdf::models::eval_deg(f.model, &f.params, p.geometry);
            let rel = (model - p.fr) / p.fr;
            Some(if rel.abs() > FULL_SCALE {
                Cell::Marked(diverging(rel))
            } else {
                Cell::Colour(diverging(rel))
            })
        };
        let points = &self.data.points;
        let mut entries = vec![Entry::new("not measured", Key::Square(UNMEASURED))];
        if points.iter().any(|p| p.fr.is_nan() || p.fr <= 0.0) {
            entries.push(Entry::new(
                format!("{} f_r ≤ 0", self.data.word()),
                Key::Square(NON_POSITIVE),
            ));
        }
        if points.iter().any(|p| p.flagged) {
            entries.push(Entry::new("flagged row (outlined)", Key::Line(BLACK, 1, None)));
        }
        if points.iter().any(|p| matches!(cell(p), Some(Cell::Marked(_)))) {
            entries.push(Entry::new("beyond ±20 % (dot)", Key::Dot(BLACK)));
        }
        let bar: Vec<(String, RGBColor)> = (0..=10)
            .map(|i| {
                let rel = FULL_SCALE * (1.0 - f64::from(i) / 5.0);
                let label = if i % 5 == 0 {
                    format!("{:+.0} %", rel * 100.0)
                } else {
                    String::new()
                };
                (label, diverging(rel))
            })
            .collect();
        let plot = with_colour_bar(&root, &entries, None, &bar, 14)?;
        geometry_map(&plot, self.data, cell)
    }
}

/// The sample's colour (sRGB under D65) at every measured geometry, absolute: the
/// perfect diffuser (Y = 100) is sRGB white.
pub struct Swatches<'a> {
    /// The session.
    pub data: &'a SessionData,
    /// The white of the session's colorimetry (Y = 100).
    pub white: [f64; 3],
}

impl Plot for Swatches<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let root = titled(
            root,
            "colour at each geometry: sRGB under D65, absolute (the perfect diffuser is white)",
        )?;
        let cell = |p: &Point| {
            if !p.xyz.iter().all(|v| v.is_finite()) {
                return None;
            }
            let (xr, zr) = crate::report::render::chromaticity(std::slice::from_ref(p), self.white);
            let y = p.xyz[1] / 100.0;
            // The linear colour once: encoded for the cell, compared with white for the mark.
            let lin = crate::color::linear_srgb([y * xr, y, y * zr]);
            let [r, g, b] = lin.map(crate::report::render::encode);
            let c = RGBColor(r, g, b);
            Some(if lin.iter().any(|v| *v > 1.0) {
                Cell::Marked(c)
            } else {
                Cell::Colour(c)
            })
        };
        let points = &self.data.points;
        let mut entries = vec![Entry::new("not measured", Key::Square(UNMEASURED))];
        if points.iter().any(|p| matches!(cell(p), Some(Cell::Marked(_)))) {
            entries.push(Entry::new("beyond sRGB white, clipped (dot)", Key::Dot(BLACK)));
        }
        if points.iter().any(|p| p.flagged) {
            entries.push(Entry::new("flagged row (outlined)", Key::Line(BLACK, 1, None)));
        }
        let plot = with_legend(&root, &entries)?;
        geometry_map(&plot, self.data, cell)
    }
}

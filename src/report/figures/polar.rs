//! f_r in polar form at one incidence, on axes of equal scale: the radius is
//! f_r, the angle the signed viewing angle from the normal (retro side left),
//! with the source (and retro) direction, the mirror direction and the
//! source's occluded cone marked.

use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use super::{Entry, Key, MEASURED, Plot, UNMEASURED, across, err, model_color, spans, tick, titled, with_legend};
use crate::report::data::{FitRecord, SessionData};
use crate::units::sample_directions;

/// One incidence, every orientation.
pub struct Polar<'a> {
    /// The session.
    pub data: &'a SessionData,
    /// Incidence, degrees.
    pub incidence: f64,
    /// The model drawn (the best joint fit).
    pub model: Option<&'a FitRecord>,
    /// Half-width of the cone about the source the detector cannot enter, degrees.
    pub occlusion: f64,
}

/// Colour of the source (and retro) direction.
pub const SOURCE: RGBColor = RGBColor(230, 0, 0);
/// Colour of the mirror direction.
pub const MIRROR: RGBColor = RGBColor(60, 60, 60);
/// Colour of the rings and spokes.
pub const GRID: RGBColor = RGBColor(205, 205, 205);
/// The dash of each orientation's curve (solid for the first), and its marker size.
const DASHES: [Option<(u32, u32)>; 4] = [None, Some((10, 5)), Some((3, 4)), Some((14, 4))];
/// The grey of each orientation's measured points.
const GREYS: [RGBColor; 4] = [
    MEASURED,
    RGBColor(95, 95, 95),
    RGBColor(160, 160, 160),
    RGBColor(60, 60, 60),
];

/// A round step for `n` rings up to at least `r`: 1, 2 or 5 × 10^k.
pub fn ring_step(r: f64, n: f64) -> f64 {
    let raw = (r / n).max(1e-12);
    let k = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * k)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * k)
}

impl Polar<'_> {
    /// The legend: the directions, the occluded cone, each orientation's points and curve.
    pub fn entries(&self) -> Vec<Entry> {
        let mut e = vec![
            Entry::new("source and retro direction", Key::Line(SOURCE, 3, None)),
            Entry::new("mirror direction", Key::Line(MIRROR, 1, Some((6, 4)))),
            Entry::new(
                format!("source cone ±{:.0}° (no data)", self.occlusion),
                Key::Square(UNMEASURED),
            ),
        ];
        for (k, o) in self.data.orientations().iter().enumerate() {
            e.push(Entry::new(
                format!("{} ψ {o:.0}°", self.data.word()),
                Key::Dot(GREYS[k % GREYS.len()]),
            ));
            if let Some(f) = self.model {
                let name = format!("{} ψ {o:.0}°", f.model.name());
                e.push(Entry::new(
                    name,
                    Key::Line(model_color(f.model.name()), 2, DASHES[k % DASHES.len()]),
                ));
            }
        }
        e
    }
}

impl Plot for Polar<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let root = titled(
            root,
            &format!(
                "θi {:.0}°: f_r (radius, 1/sr) against the viewing angle θv, every orientation",
                self.incidence + 0.0
            ),
        )?;
        let area = with_legend(&root, &self.entries())?;
        let mine: Vec<_> = self
            .data
            .points
            .iter()
            .filter(|p| p.inc.round() == self.incidence && p.fr > 0.0)
            .collect();
        // Each orientation's curve, (θv, f_r) over the spans measured there.
        let orientations = self.data.orientations();
        let curves: Vec<Vec<Vec<(f64, f64)>>> = orientations
            .iter()
            .map(|o| {
                let Some(f) = self.model else { return Vec::new() };
                let views: Vec<f64> = mine.iter().filter(|p| p.orientation == *o).map(|p| p.rcv).collect();
                spans(&views)
                    .into_iter()
                    .map(|span| {
                        across(span, 0.5)
                            .into_iter()
                            .map(|v| {
                                let (l, d) = sample_directions(self.incidence, v, 0.0, *o);
                                (v, f.model.eval(&f.params, l, d))
                            })
                            .collect()
                    })
                    .collect()
            })
            .collect();
        let peak = curves
            .iter()
            .flatten()
            .flatten()
            .map(|(_, f)| *f)
            .filter(|f| f.is_finite());
        let fmax = mine.iter().map(|p| p.fr).chain(peak).fold(1e-3, f64::max);
        let step = ring_step(fmax, 4.0);
        let rings = (fmax / step).ceil().max(1.0);
        let r = step * rings;
        // Equal scale: the x range follows the plotting area's aspect in pixels,
        // read off a first build of the chart (its margins are plotters' to place).
        // The half disc and its labels need 2.24 r across and 1.14 r up; whichever
        // the aspect leaves short is widened.
        let build = |half: f64, top: f64| {
            ChartBuilder::on(&area)
                .margin(24)
                .build_cartesian_2d(-half..half, -0.06 * r..top)
                .map_err(err)
        };
        let (pw, ph) = build(r, r)?.plotting_area().dim_in_pixel();
        let aspect = f64::from(pw.max(1)) / f64::from(ph.max(1));
        let (half, up) = if 2.24 * r / aspect > 1.14 * r {
            (1.12 * r, 2.24 * r / aspect)
        } else {
            (1.14 * r * aspect / 2.0, 1.14 * r)
        };
        let mut chart = build(half, up - 0.06 * r)?;
        let at = |v: f64, f: f64| (f * v.to_radians().sin(), f * v.to_radians().cos());
        let font = ("sans-serif", 12).into_font().color(&RGBColor(90, 90, 90));
        // The occluded cone about the source.
        let src = -self.incidence;
        let mut wedge = vec![(0.0, 0.0)];
        wedge.extend(
            across((src - self.occlusion, src + self.occlusion), 1.0)
                .into_iter()
                .map(|v| at(v, r)),
        );
        chart
            .draw_series(std::iter::once(Polygon::new(wedge, UNMEASURED.filled())))
            .map_err(err)?;
        for i in 1..=rings as i32 {
            let f = step * f64::from(i);
            let arc: Vec<(f64, f64)> = across((-90.0, 90.0), 1.0).into_iter().map(|v| at(v, f)).collect();
            chart.draw_series(LineSeries::new(arc, GRID)).map_err(err)?;
            chart
                .draw_series(std::iter::once(Text::new(
                    tick(&f),
                    (f * 0.02, f + 0.01 * r),
                    font.clone(),
                )))
                .map_err(err)?;
        }
        for v in (-90..=90).step_by(30) {
            let v = f64::from(v);
            chart
                .draw_series(LineSeries::new(vec![(0.0, 0.0), at(v, r)], GRID))
                .map_err(err)?;
            let (x, y) = at(v, r * 1.03);
            let label = Text::new(format!("{v:+.0}°"), (x - 0.03 * r, y + 0.02 * r), font.clone());
            chart.draw_series(std::iter::once(label)).map_err(err)?;
        }
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(0.0, 0.0), at(src, r)],
                SOURCE.stroke_width(3),
            )))
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(DashedPathElement::new(
                vec![(0.0, 0.0), at(self.incidence, r)],
                6,
                4,
                MIRROR.stroke_width(1),
            )))
            .map_err(err)?;
        for (k, (o, curve)) in orientations.iter().zip(&curves).enumerate() {
            let grey = GREYS[k % GREYS.len()];
            chart
                .draw_series(
                    mine.iter()
                        .filter(|p| p.orientation == *o)
                        .map(|p| Circle::new(at(p.rcv, p.fr), 3, grey.filled())),
                )
                .map_err(err)?;
            let Some(f) = self.model else { continue };
            let c = model_color(f.model.name()).stroke_width(2);
            for segment in curve {
                let xy: Vec<(f64, f64)> = segment.iter().map(|(v, f)| at(*v, *f)).collect();
                match DASHES[k % DASHES.len()] {
                    None => chart.draw_series(LineSeries::new(xy, c)).map_err(err)?,
                    Some((dash, gap)) => chart
                        .draw_series(DashedLineSeries::new(xy, dash as i32, gap as i32, c))
                        .map_err(err)?,
                };
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::ring_step;

    #[test]
    fn rings_fall_on_round_values() {
        assert_eq!(ring_step(0.083, 4.0), 0.05);
        assert_eq!(ring_step(0.03, 4.0), 0.01);
        assert_eq!(ring_step(0.7, 4.0), 0.2);
    }
}

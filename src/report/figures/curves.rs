//! f_r in the plane of incidence at one orientation: a panel per incidence
//! (small multiples on one scale), measured points with their uncertainty and
//! the chosen models' curves over the measured spans.

use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;

use super::{Entry, Key, MEASURED, Plot, UNMEASURED, across, decades, err, model_color, spans, tick, with_legend};
use crate::report::data::{FitRecord, SessionData};
use crate::units::sample_directions;

/// The small multiples of one orientation.
pub struct Curves<'a> {
    /// The session.
    pub data: &'a SessionData,
    /// Orientation ψ, degrees.
    pub orientation: f64,
    /// Logarithmic f_r axis.
    pub log: bool,
    /// The models drawn (joint fits).
    pub models: Vec<&'a FitRecord>,
    /// Half-width of the cone about the source the detector cannot enter, degrees.
    pub occlusion: f64,
}

/// A model's curve segments at one incidence.
type Curve<'a> = (&'a FitRecord, f64, Vec<Vec<(f64, f64)>>);

/// Columns of the grid of panels.
const COLUMNS: usize = 3;

impl Curves<'_> {
    /// The legend: measured points, each model, the occluded cone.
    pub fn entries(&self) -> Vec<Entry> {
        let mut e = vec![Entry::new(
            format!("{} (±u, k = 1)", self.data.word()),
            Key::Dot(MEASURED),
        )];
        for f in &self.models {
            e.push(Entry::new(
                f.model.name(),
                Key::Line(model_color(f.model.name()), 2, None),
            ));
        }
        e.push(Entry::new("source cone (no data)", Key::Square(UNMEASURED)));
        e
    }

    /// `f` at incidence `inc` over each span of the views measured there, 0.5° apart.
    fn curve(&self, f: &FitRecord, inc: f64) -> Vec<Vec<(f64, f64)>> {
        let views: Vec<f64> = self
            .data
            .points
            .iter()
            .filter(|p| p.orientation == self.orientation && p.inc.round() == inc && p.fr > 0.0)
            .map(|p| p.rcv)
            .collect();
        spans(&views)
            .into_iter()
            .map(|span| {
                let views = across(span, 0.5);
                let pairs = views.iter().map(|v| sample_directions(inc, *v, 0.0, self.orientation));
                // One batched evaluation per span (a cloth model's set-up is paid once).
                let fr = crate::brdf::models::eval_pairs(f.model, &f.params, pairs);
                views.into_iter().zip(fr).collect()
            })
            .collect()
    }

    #[allow(clippy::too_many_arguments)]
    fn panel<DB: DrawingBackend, Y>(
        &self,
        area: &DrawingArea<DB, Shift>,
        inc: f64,
        y: Y,
        lo: f64,
        hi: f64,
        curves: &[Curve<'_>],
    ) -> Result<(), String>
    where
        Y: AsRangedCoord<Value = f64>,
        Y::CoordDescType: ValueFormatter<f64>,
    {
        let mut chart = ChartBuilder::on(area)
            .caption(format!("θi {:.0}°", inc + 0.0), ("sans-serif", 16))
            .margin(6)
            .x_label_area_size(34)
            .y_label_area_size(56)
            .build_cartesian_2d(-90f64..90f64, y)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("θv (°), − retro side")
            .y_desc("f_r (1/sr)")
            .x_labels(7)
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(err)?;
        // The source's cone: the detector cannot look there, so nothing is drawn across it.
        let src = -inc;
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(src - self.occlusion, lo), (src + self.occlusion, hi)],
                UNMEASURED.filled(),
            )))
            .map_err(err)?;
        let mine: Vec<_> = self
            .data
            .points
            .iter()
            .filter(|p| p.orientation == self.orientation && p.inc.round() == inc && p.fr > 0.0)
            .collect();
        chart
            .draw_series(mine.iter().map(|p| {
                let u = p.fr * p.u_rel.max(0.0);
                ErrorBar::new_vertical(p.rcv, (p.fr - u).max(p.fr * 0.5), p.fr, p.fr + u, MEASURED.filled(), 4)
            }))
            .map_err(err)?;
        chart
            .draw_series(mine.iter().map(|p| Circle::new((p.rcv, p.fr), 2, MEASURED.filled())))
            .map_err(err)?;
        for f in &self.models {
            let c = model_color(f.model.name());
            for segment in curves
                .iter()
                .filter(|c| std::ptr::eq(c.0, *f) && c.1 == inc)
                .flat_map(|c| &c.2)
            {
                // Within the axis only: a run leaves off where the curve leaves it.
                for run in segment.split(|(_, y)| !(lo..=hi).contains(y)).filter(|r| r.len() > 1) {
                    chart
                        .draw_series(LineSeries::new(run.iter().copied(), c.stroke_width(2)))
                        .map_err(err)?;
                }
            }
        }
        Ok(())
    }
}

impl Plot for Curves<'_> {
    fn size(&self) -> (u32, u32) {
        let rows = self.data.incidences().len().div_ceil(COLUMNS);
        (1200, 40 + 300 * rows.max(1) as u32)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(err)?;
        let scale = if self.log { "log" } else { "linear" };
        let root = root
            .titled(
                &format!(
                    "ψ {:.0}°: f_r in the plane of incidence, one panel per incidence ({scale} scale)",
                    self.orientation
                ),
                ("sans-serif", 20),
            )
            .map_err(err)?;
        let plot = with_legend(&root, &self.entries())?;
        let values: Vec<f64> = self
            .data
            .points
            .iter()
            .filter(|p| p.orientation == self.orientation && p.fr > 0.0)
            .map(|p| p.fr * (1.0 + p.u_rel.max(0.0)))
            .collect();
        let incidences = self.data.incidences();
        // Every model's curves at every incidence, once for the figure.
        let curves: Vec<Curve<'_>> = incidences
            .iter()
            .flat_map(|i| self.models.iter().map(move |f| (*f, *i, self.curve(f, *i))))
            .collect();
        // One scale for every panel, high enough for the data and every curve's peak.
        let peaks = curves
            .iter()
            .flat_map(|c| c.2.iter().flatten())
            .map(|(_, y)| *y)
            .filter(|y| y.is_finite());
        let top = values.iter().copied().chain(peaks).fold(0.0, f64::max).max(1e-3);
        let rows = incidences.len().div_ceil(COLUMNS).max(1);
        let cells = plot.split_evenly((rows, COLUMNS));
        for (inc, area) in incidences.iter().zip(&cells) {
            if self.log {
                let low = values.iter().copied().fold(f64::INFINITY, f64::min).min(top) / 1.5;
                let r = decades(low, top);
                let (lo, hi) = (r.start, r.end);
                self.panel(area, *inc, r.log_scale(), lo, hi, &curves)?;
            } else {
                let hi = top * 1.1;
                self.panel(area, *inc, 0.0..hi, 0.0, hi, &curves)?;
            }
        }
        Ok(())
    }
}

//! How each fit's cost fell: the GA's best per generation on its subsample,
//! then the polish on every sample down to the final cost.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{Entry, Key, Plot, decades, err, model_color, tick, titled, with_legend};

/// One model's record.
pub struct Trace<'a> {
    /// Model name.
    pub model: &'a str,
    /// Best cost of each GA generation (the best restart).
    pub ga: &'a [f64],
    /// The final polish on every sample: its cost at the start and after each
    /// accepted step; or, from files that did not record it, the final cost alone.
    pub polish: Vec<f64>,
}

/// Every model of a group.
pub struct ConvergencePlot<'a> {
    /// The traces.
    pub traces: Vec<Trace<'a>>,
    /// Which group they are.
    pub group: String,
}

impl ConvergencePlot<'_> {
    /// The legend: a line per model, the polish's step.
    pub fn entries(&self) -> Vec<Entry> {
        let mut e: Vec<Entry> = self
            .traces
            .iter()
            .map(|t| Entry::new(t.model, Key::Line(model_color(t.model), 2, None)))
            .collect();
        // The polish is drawn dashed in each model's colour; the key shows the first.
        if let Some(t) = self.traces.first() {
            e.push(Entry::new(
                "polish (dashed)",
                Key::Line(model_color(t.model), 2, Some((4, 3))),
            ));
        }
        e
    }
}

impl Plot for ConvergencePlot<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let root = titled(root, &format!("convergence ({}): the GA, then the polish", self.group))?;
        let area = with_legend(&root, &self.entries())?;
        let all = self
            .traces
            .iter()
            .flat_map(|t| t.ga.iter().copied().chain(t.polish.iter().copied()))
            .filter(|v| *v > 0.0 && v.is_finite());
        let (lo, hi) = all.fold((f64::INFINITY, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
        let gens = self.traces.iter().map(|t| t.ga.len()).max().unwrap_or(1).max(2);
        // The polish's steps follow the last generation.
        let steps = self.traces.iter().map(|t| t.polish.len()).max().unwrap_or(0);
        let end = (gens + steps) as f64;
        let mut chart = ChartBuilder::on(&area)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(80)
            .build_cartesian_2d(0f64..end, decades(lo, hi).log_scale())
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("GA generation, then the polish's accepted steps (dashed)")
            .y_desc("best objective")
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(err)?;
        for t in &self.traces {
            let c = model_color(t.model);
            let ga: Vec<(f64, f64)> =
                t.ga.iter()
                    .enumerate()
                    .filter(|(_, v)| **v > 0.0 && v.is_finite())
                    .map(|(g, v)| (g as f64, *v))
                    .collect();
            chart
                .draw_series(LineSeries::new(ga.clone(), c.stroke_width(2)))
                .map_err(err)?;
            // The polish continues from the GA's last generation, one step per accepted move.
            let start = ga.last().map_or(0.0, |p| p.0);
            let mut polish: Vec<(f64, f64)> = ga.last().copied().into_iter().collect();
            polish.extend(
                t.polish
                    .iter()
                    .enumerate()
                    .filter(|(_, v)| **v > 0.0 && v.is_finite())
                    .map(|(k, v)| (start + 1.0 + k as f64, *v)),
            );
            if polish.len() > 1 {
                chart
                    .draw_series(DashedLineSeries::new(polish.clone(), 4, 3, c.stroke_width(2)))
                    .map_err(err)?;
                if let Some(end) = polish.last() {
                    chart
                        .draw_series(std::iter::once(Circle::new(*end, 4, c.filled())))
                        .map_err(err)?;
                }
            }
        }
        Ok(())
    }
}

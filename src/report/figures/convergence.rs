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
    /// The cost after the final polish on every sample.
    pub polished: f64,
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
                "polish, on every sample (dashed)",
                Key::Line(model_color(t.model), 1, Some((4, 4))),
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
            .flat_map(|t| t.ga.iter().copied().chain(std::iter::once(t.polished)))
            .filter(|v| *v > 0.0 && v.is_finite());
        let (lo, hi) = all.fold((f64::INFINITY, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
        let gens = self.traces.iter().map(|t| t.ga.len()).max().unwrap_or(1).max(2);
        // The polish is drawn as one more step after the last generation.
        let end = gens as f64 + 1.0;
        let mut chart = ChartBuilder::on(&area)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(80)
            .build_cartesian_2d(0f64..end, decades(lo, hi).log_scale())
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("GA generation; the last step is the polish on every sample")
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
            if let Some(last) = ga
                .last()
                .copied()
                .filter(|_| t.polished > 0.0 && t.polished.is_finite())
            {
                chart
                    .draw_series(DashedLineSeries::new(
                        vec![last, (end - 0.5, t.polished)],
                        4,
                        4,
                        c.stroke_width(1),
                    ))
                    .map_err(err)?;
                chart
                    .draw_series(std::iter::once(Circle::new((end - 0.5, t.polished), 4, c.filled())))
                    .map_err(err)?;
            }
        }
        Ok(())
    }
}

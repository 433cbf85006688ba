//! The ranking and the metrics as dot plots on logarithmic axes: a dot per
//! model in the model's colour on a faint guide, so no bar starts from an
//! arbitrary baseline.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{Plot, decades, err, model_color, slot_label, tick, titled};
use crate::report::data::FitRecord;

/// Guide lines behind the dots.
const GUIDE: RGBColor = RGBColor(225, 225, 225);

/// Draws one dot plot of `values` (a row per fit, best first) on `area`.
fn dots<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    fits: &[&FitRecord],
    values: &[f64],
    caption: &str,
    x_desc: &str,
    font: u32,
) -> Result<(), String> {
    let n = fits.len().max(1);
    let finite = values.iter().copied().filter(|v| *v > 0.0 && v.is_finite());
    let (lo, hi) = finite.fold((f64::INFINITY, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
    let range = decades(lo, hi);
    let names: Vec<&str> = fits.iter().map(|f| f.model.name()).collect();
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", font + 4))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(130)
        .build_cartesian_2d(range.clone().log_scale(), 0f64..n as f64)
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_y_mesh()
        .y_labels(2 * n + 1)
        .y_label_formatter(&|y| slot_label(*y, &names))
        .x_desc(x_desc)
        .x_label_formatter(&tick)
        .label_style(("sans-serif", font))
        .draw()
        .map_err(err)?;
    for (i, (f, v)) in fits.iter().zip(values).enumerate() {
        let y = n as f64 - i as f64 - 0.5;
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(range.start, y), (range.end, y)],
                GUIDE,
            )))
            .map_err(err)?;
        if *v > 0.0 && v.is_finite() {
            let c = model_color(f.model.name());
            chart
                .draw_series(std::iter::once(Circle::new((*v, y), 6, c.filled())))
                .map_err(err)?;
        }
    }
    Ok(())
}

/// The objective of every fit of a group, best at the top.
pub struct Ranking<'a> {
    /// The fits, best first.
    pub fits: Vec<&'a FitRecord>,
    /// Which group they are.
    pub group: String,
}

impl Plot for Ranking<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(err)?;
        let logs: Vec<f64> = self.fits.iter().map(|f| f.log).collect();
        dots(
            root,
            &self.fits,
            &logs,
            &format!("model ranking ({}): objective, lower is better", self.group),
            "Löw's log metric on cosine-weighted values (log axis)",
            14,
        )
    }
}

/// How a metric is read off a fit.
type Metric = fn(&FitRecord) -> f64;

/// Every metric of one group's fits, a dot plot each, best first.
pub struct Metrics<'a> {
    /// The fits, best first.
    pub fits: Vec<&'a FitRecord>,
    /// Which group they are.
    pub group: String,
}

impl Plot for Metrics<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let root = titled(
            root,
            &format!("metrics of the {} fits (lower is better, log axes)", self.group),
        )?;
        let metrics: [(&str, &str, Metric); 4] = [
            ("log metric (the objective)", "", |f| f.log),
            ("RMS, cosine-weighted", "1/sr", |f| f.rms_cos),
            ("RMS of cube roots", "(1/sr)^(1/3)", |f| f.rms_cbrt),
            ("largest error", "1/sr", |f| f.max_err),
        ];
        for (area, (title, unit, value)) in root.split_evenly((2, 2)).iter().zip(metrics) {
            let vals: Vec<f64> = self.fits.iter().map(|f| value(f)).collect();
            dots(area, &self.fits, &vals, title, unit, 11)?;
        }
        Ok(())
    }
}

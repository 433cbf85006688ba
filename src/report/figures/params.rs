//! Per-orientation parameters against the orientation ψ: how a model's fitted
//! lobe turns with the sample, each value with its uncertainty, beside the
//! joint fit's.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{Entry, Key, MEASURED, Plot, err, model_color, tick, titled, with_legend};
use crate::fit::Tie;
use crate::report::data::{FitRecord, SessionData};

/// One model's per-orientation fits.
pub struct ParamsVsPsi<'a> {
    /// The session.
    pub data: &'a SessionData,
    /// The model.
    pub model: &'static dyn crate::brdf::models::Model,
}

/// Columns of the grid of panels.
const COLUMNS: usize = 4;

impl ParamsVsPsi<'_> {
    /// The per-orientation fits of the model, by ψ ascending.
    pub fn fits(&self) -> Vec<(f64, &FitRecord)> {
        let mut v: Vec<(f64, &FitRecord)> = self
            .data
            .fits
            .iter()
            .filter(|f| f.model.name() == self.model.name())
            .filter_map(|f| {
                let psi = f.group.strip_prefix("ψ ")?.strip_suffix('°')?.parse().ok()?;
                Some((psi, f))
            })
            .collect();
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        v
    }

    /// The parameters a per-orientation fit leaves free (its isotropic variant's).
    pub fn free(&self) -> Vec<usize> {
        crate::fit::isotropic_ties(self.model)
            .iter()
            .enumerate()
            .filter(|(_, t)| **t == Tie::Free)
            .map(|(i, _)| i)
            .collect()
    }
}

impl Plot for ParamsVsPsi<'_> {
    fn size(&self) -> (u32, u32) {
        let rows = self.free().len().div_ceil(COLUMNS).max(1);
        (1200, 40 + 260 * rows as u32)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let name = self.model.name();
        let root = titled(
            root,
            &format!("{name}: each orientation's fit (± u, k = 1) against ψ, and the joint fit"),
        )?;
        let c = model_color(name);
        let entries = [
            Entry::new(format!("{name}, per orientation"), Key::Dot(c)),
            Entry::new(format!("{name}, joint"), Key::Line(MEASURED, 1, Some((6, 4)))),
        ];
        let plot = with_legend(&root, &entries)?;
        let fits = self.fits();
        let joint = self.data.joint().into_iter().find(|f| f.model.name() == name);
        let free = self.free();
        let cells = plot.split_evenly((free.len().div_ceil(COLUMNS).max(1), COLUMNS));
        for (i, area) in free.iter().zip(&cells) {
            let q = &self.model.params()[*i];
            let value = |f: &FitRecord| {
                (
                    f.params[*i],
                    f.u.get(*i).copied().filter(|u| u.is_finite()).unwrap_or(0.0),
                )
            };
            let mut lo = f64::INFINITY;
            let mut hi = f64::NEG_INFINITY;
            for (_, f) in &fits {
                let (v, u) = value(f);
                lo = lo.min(v - u);
                hi = hi.max(v + u);
            }
            if let Some(j) = joint {
                lo = lo.min(j.params[*i]);
                hi = hi.max(j.params[*i]);
            }
            let pad = if hi > lo {
                0.1 * (hi - lo)
            } else {
                0.05 * hi.abs().max(1e-3)
            };
            let (lo, hi) = (lo - pad, hi + pad);
            let mut chart = ChartBuilder::on(area)
                .caption(q.name, ("sans-serif", 15))
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(60)
                .build_cartesian_2d(-10f64..100f64, lo..hi)
                .map_err(err)?;
            chart
                .configure_mesh()
                .x_desc("ψ (°)")
                .x_labels(4)
                .x_label_formatter(&tick)
                .y_label_formatter(&tick)
                .label_style(("sans-serif", 11))
                .draw()
                .map_err(err)?;
            if let Some(j) = joint {
                let v = j.params[*i];
                chart
                    .draw_series(DashedLineSeries::new(
                        vec![(-10.0, v), (100.0, v)],
                        6,
                        4,
                        MEASURED.stroke_width(1),
                    ))
                    .map_err(err)?;
            }
            chart
                .draw_series(fits.iter().map(|(psi, f)| {
                    let (v, u) = value(f);
                    ErrorBar::new_vertical(*psi, v - u, v, v + u, c.filled(), 6)
                }))
                .map_err(err)?;
            chart
                .draw_series(
                    fits.iter()
                        .map(|(psi, f)| Circle::new((*psi, value(f).0), 4, c.filled())),
                )
                .map_err(err)?;
        }
        Ok(())
    }
}

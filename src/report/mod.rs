//! `gonio report`: one self-contained HTML page per session (inline SVG, the
//! preview as an embedded PNG, no network), and every figure also as SVG and PNG.
//!
//! Edge layer: reads the session's files (`data`), draws the plots
//! (`figures`), renders the preview (`render`) and writes the page (`page`).
//! Whatever is missing — fits, orientations, the end of an interrupted sweep —
//! is said on the page instead of failing.

pub mod data;
pub mod export;
pub mod figures;
pub mod page;
pub mod render;

use std::path::{Path, PathBuf};

use anyhow::Result;

use crate::color::Weights;
use data::{FitRecord, SessionData};
use figures::{ConvergencePlot, Curves, Figure, Metrics, Polar, Ranking, Residuals, Swatches, render as draw};

/// What was written.
pub struct Written {
    /// The page.
    pub index: PathBuf,
    /// Every figure's file stem.
    pub figures: Vec<String>,
    /// The preview's panels, left to right.
    pub preview_panels: Vec<String>,
}

/// The session's colorimetry white (Y = 100), from its header (D65/10° when it names none).
pub fn white(data: &SessionData) -> [f64; 3] {
    let c = crate::session::measurements::colorimetry(&data.meta).unwrap_or_default();
    let w = Weights::new(c).white;
    [w.x, w.y, w.z]
}

/// The models a curve plot and the preview show: the fitted silk-ward, and the best
/// other model (the thesis's best standard model), both joint fits.
fn shown(data: &SessionData) -> Vec<&FitRecord> {
    let joint = data.joint();
    let silk = joint.iter().find(|f| f.model.name() == "silk-ward").copied();
    let other = joint.iter().find(|f| f.model.name() != "silk-ward").copied();
    silk.into_iter().chain(other).collect()
}

/// A file-name form of a fit group: `joint`, `psi0`, `psi90`.
pub(crate) fn slug(group: &str) -> String {
    group.replace("ψ ", "psi").replace(['°', ' '], "")
}

/// Writes the report of the session in `session` into `out` (default `session/report`).
pub fn write(session: &Path, out: Option<&Path>) -> Result<Written> {
    let data = SessionData::load(session)?;
    let dir = out.map_or_else(|| session.join("report"), Path::to_path_buf);
    std::fs::create_dir_all(&dir)
        .map_err(|e| crate::error::UsageError(format!("cannot create the output directory {}: {e}", dir.display())))?;
    let mut figs: Vec<Figure> = Vec::new();
    let models = shown(&data);
    for o in data.orientations() {
        for log in [false, true] {
            let scale = if log { "log" } else { "linear" };
            let plot = Curves {
                data: &data,
                orientation: o,
                incidence: None,
                log,
                models: models.clone(),
            };
            let title =
                format!("ψ {o:.0}°: measured f_r, the fitted silk-ward and the best other model, {scale} scale");
            figs.push(draw(&plot, &dir, &format!("curves-psi{o:.0}-{scale}"), &title)?);
            for inc in data.incidences() {
                let plot = Curves {
                    data: &data,
                    orientation: o,
                    incidence: Some(inc),
                    log,
                    models: data.joint(),
                };
                let title = format!(
                    "ψ {o:.0}°, θi {:.0}°: measured f_r and every joint fit, {scale} scale",
                    inc + 0.0
                );
                let name = format!("curves-psi{o:.0}-inc{:.0}-{scale}", inc + 0.0);
                figs.push(draw(&plot, &dir, &name, &title)?);
            }
        }
    }
    let silk = models.iter().copied().find(|f| f.model.name() == "silk-ward");
    for inc in data.incidences() {
        let plot = Polar {
            data: &data,
            incidence: inc,
            model: silk,
        };
        let title = format!("θi {:.0}°: polar plot of f_r, every orientation", inc + 0.0);
        figs.push(draw(&plot, &dir, &format!("polar-inc{:.0}", inc + 0.0), &title)?);
    }
    let joint = data.joint();
    if !joint.is_empty() {
        let plot = Ranking {
            fits: joint.clone(),
            group: "joint".into(),
        };
        figs.push(draw(&plot, &dir, "ranking-joint", "Model ranking, joint fits")?);
    }
    let mut groups: Vec<&str> = data.fits.iter().map(|f| f.group.as_str()).collect();
    groups.dedup();
    for g in &groups {
        let mut fits: Vec<&FitRecord> = data.fits.iter().filter(|f| f.group == *g).collect();
        fits.sort_by(|a, b| crate::fit::ga::order(a.log, b.log));
        let plot = Metrics {
            fits,
            group: g.to_string(),
        };
        let title = format!("Every metric of the {g} fits");
        figs.push(draw(&plot, &dir, &format!("metrics-{}", slug(g)), &title)?);
        let curves: Vec<(&str, &[f64])> = data
            .convergence
            .iter()
            .filter(|c| c.group == *g)
            .map(|c| (c.model.as_str(), c.best.as_slice()))
            .collect();
        if !curves.is_empty() {
            let plot = ConvergencePlot {
                curves,
                group: g.to_string(),
            };
            let title = format!("GA convergence, {g} fits");
            figs.push(draw(&plot, &dir, &format!("convergence-{}", slug(g)), &title)?);
        }
    }
    for f in &joint {
        let plot = Residuals { data: &data, fit: f };
        let title = format!("Residuals of the joint {} fit", f.model.name());
        figs.push(draw(&plot, &dir, &format!("residuals-{}", f.model.name()), &title)?);
    }
    let white = white(&data);
    let plot = Swatches { data: &data, white };
    figs.push(draw(&plot, &dir, "swatches", "The sample's colour at each geometry")?);
    let mut panels: Vec<render::Panel<'_>> = models
        .iter()
        .map(|f| {
            let f = *f;
            let p: render::Panel<'_> = (
                format!("{} (fitted)", f.model.name()),
                Box::new(move |l, v| f.model.eval(&f.params, l, v)),
            );
            p
        })
        .collect();
    let points = &data.points;
    panels.push((
        "measured (nearest in-plane sample)".into(),
        Box::new(move |l, v| render::nearest_measured(points, l, v)),
    ));
    let preview = dir.join("preview.png");
    render::write_preview(&data, white, &panels, &preview)?;
    let png = std::fs::read(&preview).map_err(crate::session::io_err(&preview))?;
    let names: Vec<String> = panels.iter().map(|p| p.0.clone()).collect();
    let html = page::html(&data, &figs, &names, &png);
    let index = dir.join("index.html");
    std::fs::write(&index, html).map_err(crate::session::io_err(&index))?;
    Ok(Written {
        index,
        figures: figs.into_iter().map(|f| f.name).collect(),
        preview_panels: names,
    })
}

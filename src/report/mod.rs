//! `gonio report`: one self-contained HTML page per session (inline SVG, the
//! renders as embedded PNG, no network), and every figure also as SVG and PNG.
//!
//! Edge layer: reads the session's files (`data`), draws the plots
//! (`figures`), renders the cloth (`scene`, with `render`'s colour and
//! interpolation of the measurements) and writes the page (`page`).
//! Whatever is missing — fits, orientations, the end of an interrupted sweep —
//! is said on the page instead of failing.

pub mod data;
pub mod export;
pub mod figures;
pub mod page;
pub mod render;
pub mod scene;

use std::path::{Path, PathBuf};

use anyhow::Result;

use crate::color::Weights;
use data::{FitRecord, SessionData};
use figures::{
    Albedo, ConvergencePlot, Curves, Figure, Goniocolour, Hemisphere, Lobe, Metrics, OrientationDifference,
    ParamsVsPsi, Polar, Ranking, Residuals, Slice, Spectra, Swatches, Trace, render as draw,
};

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

/// The models the curve plots show: the three best joint fits, and the joint
/// silk-ward (the thesis's proposal) when it is not among them.
fn shown(data: &SessionData) -> Vec<&FitRecord> {
    let joint = data.joint();
    let mut v: Vec<&FitRecord> = joint.iter().take(3).copied().collect();
    if let Some(silk) = joint.iter().find(|f| f.model.name() == "silk-ward")
        && !v.iter().any(|f| f.model.name() == "silk-ward")
    {
        v.push(silk);
    }
    v
}

/// The models the preview renders: the joint silk-ward and the best other joint fit.
fn previewed(data: &SessionData) -> Vec<&FitRecord> {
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
    let occlusion = data.occlusion();
    let word = data.word();
    for o in data.orientations() {
        for log in [false, true] {
            let scale = if log { "log" } else { "linear" };
            let plot = Curves {
                data: &data,
                orientation: o,
                log,
                models: models.clone(),
                occlusion,
            };
            let names: Vec<&str> = models.iter().map(|f| f.model.name()).collect();
            let title = format!(
                "ψ {o:.0}°: {word} f_r in the plane of incidence and the joint fits of {}, {scale} scale; curves only where the sweep measured",
                names.join(", ")
            );
            figs.push(draw(&plot, &dir, &format!("curves-psi{o:.0}-{scale}"), &title)?);
        }
    }
    // The polar plots carry the best joint fit.
    let best = data.joint().first().copied();
    for inc in data.incidences() {
        let plot = Polar {
            data: &data,
            incidence: inc,
            model: best,
            occlusion,
        };
        let title = format!(
            "θi {:.0}°: polar plot of {word} f_r at every orientation{}",
            inc + 0.0,
            best.map_or(String::new(), |f| format!(
                ", with the best joint fit, {}",
                f.model.name()
            ))
        );
        figs.push(draw(&plot, &dir, &format!("polar-inc{:.0}", inc + 0.0), &title)?);
    }
    // The views of the best joint fit: the hemisphere and the lobe per incidence, the image slice.
    if let Some(best) = data.joint().first().copied() {
        for inc in data.incidences() {
            let plot = Hemisphere::new(&data, best, inc);
            let title = format!(
                "θi {:.0}°: f_r of the joint {} fit over the hemisphere, each orientation, with every {word} geometry",
                inc + 0.0,
                best.model.name()
            );
            figs.push(draw(&plot, &dir, &format!("hemisphere-inc{:.0}", inc + 0.0), &title)?);
            let plot = Lobe {
                data: &data,
                fit: best,
                incidence: inc,
            };
            let title = format!(
                "θi {:.0}°: the joint {} fit's lobe in 3-D",
                inc + 0.0,
                best.model.name()
            );
            figs.push(draw(&plot, &dir, &format!("lobe-inc{:.0}", inc + 0.0), &title)?);
        }
        let plot = Slice::new(&data, best);
        let title = format!("The joint {} fit as a half/difference image slice", best.model.name());
        figs.push(draw(&plot, &dir, "slice-joint", &title)?);
    }
    let mut groups: Vec<&str> = data.fits.iter().map(|f| f.group.as_str()).collect();
    groups.dedup();
    for g in &groups {
        let mut fits: Vec<&FitRecord> = data.fits.iter().filter(|f| f.group == *g).collect();
        fits.sort_by(|a, b| crate::fit::ga::order(a.log, b.log));
        let plot = Ranking {
            fits: fits.clone(),
            group: g.to_string(),
        };
        let title = format!("Model ranking, {g} fits: the objective of each");
        figs.push(draw(&plot, &dir, &format!("ranking-{}", slug(g)), &title)?);
        let plot = Metrics {
            fits: fits.clone(),
            group: g.to_string(),
        };
        let title = format!("Every metric of the {g} fits");
        figs.push(draw(&plot, &dir, &format!("metrics-{}", slug(g)), &title)?);
        let traces: Vec<Trace<'_>> = data
            .convergence
            .iter()
            .filter(|c| c.group == *g)
            .map(|c| Trace {
                model: c.model.as_str(),
                ga: c.best.as_slice(),
                polish: if c.polish.is_empty() {
                    fits.iter()
                        .find(|f| f.model.name() == c.model)
                        .map(|f| f.log)
                        .into_iter()
                        .collect()
                } else {
                    c.polish.clone()
                },
            })
            .collect();
        if !traces.is_empty() {
            let plot = ConvergencePlot {
                traces,
                group: g.to_string(),
            };
            let title = format!("Convergence of the {g} fits: the GA's best per generation, then the polish");
            figs.push(draw(&plot, &dir, &format!("convergence-{}", slug(g)), &title)?);
        }
    }
    // Each model fitted per orientation: its parameters against ψ.
    let mut per_orientation: Vec<&'static dyn crate::brdf::models::Model> = Vec::new();
    for f in data.fits.iter().filter(|f| f.group.starts_with("ψ ")) {
        if !per_orientation.iter().any(|m| m.name() == f.model.name()) {
            per_orientation.push(f.model);
        }
    }
    for model in per_orientation {
        let plot = ParamsVsPsi { data: &data, model };
        if plot.fits().len() > 1 {
            let title = format!("{}: the per-orientation fits' parameters against ψ", model.name());
            figs.push(draw(&plot, &dir, &format!("params-psi-{}", model.name()), &title)?);
        }
    }
    for f in &data.joint() {
        let plot = Residuals { data: &data, fit: f };
        let title = format!("Residuals of the joint {} fit", f.model.name());
        figs.push(draw(&plot, &dir, &format!("residuals-{}", f.model.name()), &title)?);
    }
    // Colour science: spectra at key geometries, goniocolorimetry, anisotropy, albedo.
    let incidences = data.incidences();
    for inc in &incidences {
        let plot = Spectra {
            data: &data,
            incidence: *inc,
        };
        let title = format!(
            "θi {:.0}°: spectral radiance factor at the mirror, retro, brightest off-specular and normal views",
            inc + 0.0
        );
        figs.push(draw(&plot, &dir, &format!("spectra-inc{:.0}", inc + 0.0), &title)?);
    }
    for o in data.orientations() {
        let plot = Goniocolour {
            data: &data,
            orientation: o,
        };
        let title = format!("ψ {o:.0}°: L*, C*ab and hab against the aspecular angle, and a*b* paths, per incidence");
        figs.push(draw(&plot, &dir, &format!("goniocolour-psi{o:.0}"), &title)?);
    }
    if data.orientations().len() > 1 {
        let plot = OrientationDifference { data: &data };
        let title = "ΔE00 between orientations at the same incidence and viewing angle";
        figs.push(draw(&plot, &dir, "de00-orientations", title)?);
    }
    if !data.joint().is_empty() {
        let plot = Albedo { fits: data.joint() };
        let title = "Directional albedo of each joint fit against the incidence";
        figs.push(draw(&plot, &dir, "albedo-joint", title)?);
    }
    let white = white(&data);
    let plot = Swatches { data: &data, white };
    figs.push(draw(&plot, &dir, "swatches", "The sample's colour at each geometry")?);
    // The render: the fits and the measurements side by side, then a rotation series.
    let chroma = render::chromaticity(&data.points, white);
    let mut panels: Vec<scene::Panel<'_>> = previewed(&data)
        .iter()
        .map(|f| (format!("{} (fitted)", f.model.name()), scene::split_of(f), 0.0))
        .collect();
    let measured = render::Measured::new(&data.points);
    let interpolated: scene::Split<'_> = Box::new(move |pairs: &[(crate::units::Vec3, crate::units::Vec3)]| {
        pairs.iter().map(|(l, v)| (measured.eval(*l, *v), 0.0)).collect()
    });
    panels.push((
        format!("{} (interpolated in ψ, θi and θv)", data.word()),
        interpolated,
        0.0,
    ));
    let preview = dir.join("preview.png");
    scene::write(&panels, chroma, &preview)?;
    let mut renders = vec![(
        format!(
            "A cushion of the fabric, folded, seen from above: warp left–right, a key light from the upper left and a sky (which lights the body; the specular part sees the key light), tone-mapped with ACES filmic (Narkowicz's fit); the body in the sample's mean colour, the specular part neutral where the model separates them; a ±4 % checker at the threads' scale shows the weave. Left to right: {}.",
            panels.iter().map(|p| p.0.as_str()).collect::<Vec<_>>().join("; ")
        ),
        std::fs::read(&preview).map_err(crate::session::io_err(&preview))?,
    )];
    if let Some(f) = data.joint().first().copied() {
        let series: Vec<scene::Panel<'_>> = [0.0, 30.0, 60.0, 90.0]
            .into_iter()
            .map(|psi| (format!("ψ {psi:.0}°"), scene::split_of(f), psi))
            .collect();
        let rotation = dir.join("rotation.png");
        scene::write(&series, chroma, &rotation)?;
        renders.push((
            format!(
                "The same cushion with the best joint fit, {}, the warp turned by ψ = 0°, 30°, 60° and 90° (left to right): the anisotropic sheen moves with the weave.",
                f.model.name()
            ),
            std::fs::read(&rotation).map_err(crate::session::io_err(&rotation))?,
        ));
    }
    let names: Vec<String> = panels.iter().map(|p| p.0.clone()).collect();
    let html = page::html(&data, &figs, &renders);
    let index = dir.join("index.html");
    std::fs::write(&index, html).map_err(crate::session::io_err(&index))?;
    Ok(Written {
        index,
        figures: figs.into_iter().map(|f| f.name).collect(),
        preview_panels: names,
    })
}

//! Running a set of models over a data set's groups: each orientation alone
//! (isotropic variants), all jointly (anisotropic variants), or both; with each
//! fit's albedo at the measured incidences and its colour difference.
//!
//! Layer 2: the pure fitter ([`crate::fit::fit`]) over groups, with CIELAB from
//! `color`; no files.

use anyhow::{Result, bail};
use serde::Serialize;

use crate::brdf::models::{self, AlbedoGrid, Model};
use crate::color::{Colorimetry, Lab, Weights, Xyz, delta_e00, lab};
use crate::error::UsageError;
use crate::fit::{Channel, Dataset, Fit, FitConfig, Sample, Spec, Tie, fit, isotropic_ties};

/// Which fits to make.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// Each orientation alone, isotropic variants (the thesis's way).
    PerOrientation,
    /// All orientations together, anisotropic variants with φ0.
    Joint,
    /// Both.
    Both,
}

/// The most incidences whose albedo is reported; beyond them (a data set of scattered
/// geometries, such as a MERL table) it is reported every 10° over the measured range.
pub const MAX_ALBEDO_INCIDENCES: usize = 12;

/// One fit with what it was fitted to.
pub struct Fitted {
    /// Per orientation (with the orientation) or joint (None).
    pub orientation: Option<f64>,
    /// The fit.
    pub fit: Fit,
    /// Directional albedo at each measured incidence (every 10° beyond [`MAX_ALBEDO_INCIDENCES`]).
    pub albedo: Vec<(f64, f64)>,
    /// Mean and largest ΔE00 between measured and predicted colour over the samples
    /// with tristimulus values (a Y fit predicts the measured chromaticity).
    pub de00: Option<(f64, f64)>,
}

/// Mean and largest ΔE00 of fit `f` on `samples`: the predicted XYZ is each channel's
/// model for an XYZ fit, and the measured XYZ scaled by predicted/measured Y for a Y fit.
fn colour_difference(m: &dyn Model, f: &Fit, samples: &[Sample], white: [f64; 3]) -> Option<(f64, f64)> {
    let white = Xyz {
        x: white[0],
        y: white[1],
        z: white[2],
    };
    let to_xyz = |v: [f64; 3]| {
        let k = 100.0 * std::f64::consts::PI;
        Xyz {
            x: v[0] * k,
            y: v[1] * k,
            z: v[2] * k,
        }
    };
    let des: Vec<(f64, f64)> = samples
        .iter()
        .filter_map(|s| {
            let measured = s.xyz?;
            let predicted = match &f.xyz {
                Some(x) => x.params.clone().map(|p| m.eval(&p, s.l, s.v)),
                None if s.y > 0.0 => measured.map(|c| c * m.eval(&f.params, s.l, s.v) / s.y),
                None => return None,
            };
            let (a, b): (Lab, Lab) = (lab(to_xyz(measured), white), lab(to_xyz(predicted), white));
            Some((delta_e00(a, b), s.weight))
        })
        .collect();
    (!des.is_empty()).then(|| {
        // The mean weighted by the samples' weights, as every metric is.
        (
            des.iter().map(|(d, w)| w * d).sum::<f64>() / des.iter().map(|(_, w)| w).sum::<f64>(),
            des.iter().map(|(d, _)| *d).fold(0.0, f64::max),
        )
    })
}

/// The models a list names (`all`, or comma-separated names): `all` is every
/// model, the GA's set and the cloth models (`microcylinder`, `sheen`).
pub fn chosen(models: &str) -> Result<Vec<&'static dyn Model>> {
    if models.trim().eq_ignore_ascii_case("all") {
        return Ok(models::MODELS
            .iter()
            .chain(models::CLOTH_MODELS.iter())
            .copied()
            .collect());
    }
    models
        .split(',')
        .map(|n| models::any_model(n.trim()).map_err(|e| UsageError(e.to_string()).into()))
        .collect()
}

/// A key of `x` that orders as `f64::total_cmp` does (−0 as 0).
fn key(x: f64) -> u64 {
    let b = (x + 0.0).to_bits();
    if b >> 63 == 1 { !b } else { b | (1 << 63) }
}

/// The value of a [`key`].
fn unkey(k: u64) -> f64 {
    f64::from_bits(if k >> 63 == 1 { k & !(1 << 63) } else { !k })
}

/// Fits every chosen model in every chosen mode with the default settings.
pub fn fit_all(data: &Dataset, names: &str, mode: Mode, seed: u64) -> Result<Vec<Fitted>> {
    fit_all_with(data, names, mode, seed, &FitConfig::default())
}

/// Fits every chosen model in every chosen mode.
pub fn fit_all_with(data: &Dataset, names: &str, mode: Mode, seed: u64, cfg: &FitConfig) -> Result<Vec<Fitted>> {
    fit_all_observed(data, names, mode, seed, cfg, &mut |_| {})
}

/// Where a set of fits is: `done` of `total` finished, and the one now running
/// (`model` at `orientation`, None for the joint fit; None when all are done).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress<'a> {
    /// Fits finished.
    pub done: usize,
    /// Fits in all.
    pub total: usize,
    /// The fit now running.
    pub running: Option<(&'a str, Option<f64>)>,
}

/// [`fit_all_with`], telling `progress` before each fit and once all are done.
pub fn fit_all_observed(
    data: &Dataset,
    names: &str,
    mode: Mode,
    seed: u64,
    cfg: &FitConfig,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<Vec<Fitted>> {
    let ms = chosen(names)?;
    if data.samples.is_empty() {
        bail!(UsageError("no usable samples to fit".into()));
    }
    let xyz_only;
    let data = if cfg.channel == Channel::Xyz {
        // An XYZ fit uses the samples that have all three channels.
        xyz_only = Dataset {
            samples: data.samples.iter().filter(|s| s.xyz.is_some()).copied().collect(),
            ..data.clone()
        };
        if xyz_only.samples.is_empty() {
            bail!(UsageError(
                "an XYZ fit needs X, Y and Z columns with valid values; the input has none".into()
            ));
        }
        &xyz_only
    } else {
        data
    };
    let white = data.white.unwrap_or_else(|| {
        let w = Weights::new(Colorimetry::default()).white;
        [w.x, w.y, w.z]
    });
    // Distinct values through a set, so a large data set needs no list of all of them.
    let distinct = |value: &(dyn Fn(&Sample) -> f64 + Sync)| {
        use rayon::prelude::*;
        use std::collections::BTreeSet;
        let set = data
            .samples
            .par_chunks(1 << 16)
            .map(|part| part.iter().map(|s| key(value(s))).collect::<BTreeSet<u64>>())
            .reduce(BTreeSet::new, |mut a, b| {
                a.extend(b);
                a
            });
        set.into_iter().map(unkey).collect::<Vec<f64>>()
    };
    let orientations = distinct(&|s| s.orientation);
    let mut incidences = distinct(&|s| (s.l.z.acos().to_degrees() * 10.0).round() / 10.0);
    if incidences.len() > MAX_ALBEDO_INCIDENCES {
        // Scattered geometry (a MERL table): every 10° over the range measured.
        let (lo, hi) = (incidences[0], incidences[incidences.len() - 1]);
        incidences = (0..=9)
            .map(|k| f64::from(k) * 10.0)
            .filter(|i| (lo..=hi).contains(i))
            .collect();
        if incidences.is_empty() {
            incidences = vec![lo, hi];
        }
    }
    let grids: Vec<(f64, AlbedoGrid)> = {
        use rayon::prelude::*;
        incidences.par_iter().map(|i| (*i, AlbedoGrid::new(*i))).collect()
    };
    let mut out = Vec::new();
    // Each group is a slice of the data where its samples lie together (a
    // session, or data put in that order by `Dataset::group_by_orientation`), else a copy.
    let runs = data.orientation_runs();
    let copies: Vec<Vec<Sample>> = match (&runs, mode) {
        (None, Mode::PerOrientation | Mode::Both) => orientations
            .iter()
            .map(|o| data.samples.iter().filter(|s| s.orientation == *o).copied().collect())
            .collect(),
        _ => Vec::new(),
    };
    let mut groups: Vec<(Option<f64>, &[Sample])> = Vec::new();
    if mode != Mode::Joint {
        match &runs {
            Some(runs) => groups.extend(runs.iter().map(|(o, r)| (Some(*o), &data.samples[r.clone()]))),
            None => groups.extend(orientations.iter().zip(&copies).map(|(o, c)| (Some(*o), c.as_slice()))),
        }
        groups.sort_by(|a, b| a.0.unwrap_or(0.0).total_cmp(&b.0.unwrap_or(0.0)));
    }
    if mode != Mode::PerOrientation {
        groups.push((None, &data.samples));
    }
    let total = groups.len() * ms.len();
    for (orientation, samples) in &groups {
        for m in &ms {
            progress(Progress {
                done: out.len(),
                total,
                running: Some((m.name(), *orientation)),
            });
            let ties = if orientation.is_some() {
                isotropic_ties(*m)
            } else {
                vec![Tie::Free; m.params().len()]
            };
            let f = fit(Spec { model: *m, ties: &ties }, samples, cfg, seed, &mut |_| {});
            let albedo = {
                use rayon::prelude::*;
                grids.par_iter().map(|(i, g)| (*i, g.albedo(*m, &f.params))).collect()
            };
            let de00 = colour_difference(*m, &f, samples, white);
            out.push(Fitted {
                orientation: *orientation,
                fit: f,
                albedo,
                de00,
            });
        }
    }
    progress(Progress {
        done: total,
        total,
        running: None,
    });
    Ok(out)
}

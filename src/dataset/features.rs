//! The retro-reflection peak and the specular lobe of each incidence, found in the
//! measured f_r, in-plane and out-of-plane samples alike.
//!
//! The samples are grouped by orientation and incidence (θi to 0.1°, φi to 1°);
//! a group of fewer than [`MIN_SAMPLES`] is not analysed, and at most
//! [`MAX_GROUPS`] groups are (the most populated), so a table of scattered
//! geometries (a MERL table) costs one pass. In each group, with L the direction
//! to the source and R its mirror image about the normal:
//!
//! - the **retro peak** is the largest f_r within [`RETRO_WINDOW_DEG`] of L; it
//!   is a peak when it is at least twice the median f_r 5°–15° from L (its
//!   background), and none is reported where no sample lies that near the source
//!   or where L and R are too close to tell apart (near normal incidence);
//! - the **specular lobe** is the largest f_r within [`SPECULAR_WINDOW_DEG`] of R
//!   among the samples nearer R than L; it is a lobe when it is at least 1.5
//!   times the group's 10th-percentile f_r (its background).
//!
//! Each is reported with its direction, its angle from L (or R), its f_r, and its
//! full width at half maximum: the angular diameter at which f_r falls half way
//! from the peak to its background, from the mean f_r in rings around the peak
//! direction (0.25° wide for the retro peak, 1° for the lobe), interpolated
//! between the last ring above half and the first below; None when f_r stays
//! above half within the window.

use serde::Serialize;

use crate::fit::{Dataset, Sample};
use crate::units::Vec3;

/// Fewest samples in a group analysed.
pub const MIN_SAMPLES: usize = 5;
/// Most groups analysed.
pub const MAX_GROUPS: usize = 12;
/// How far from the source a retro peak is looked for, degrees.
pub const RETRO_WINDOW_DEG: f64 = 5.0;
/// How far from the mirror direction the specular lobe is looked for, degrees.
pub const SPECULAR_WINDOW_DEG: f64 = 45.0;

/// One peak: where, how high, how wide.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Peak {
    /// Polar angle of the peak's direction, degrees.
    pub theta_deg: f64,
    /// Its azimuth, degrees in [0, 360).
    pub phi_deg: f64,
    /// Its angle from the source (retro) or the mirror direction (specular), degrees.
    pub offset_deg: f64,
    /// f_r there, sr⁻¹.
    pub fr: f64,
    /// The background it stands on, sr⁻¹.
    pub background: f64,
    /// Full width at half maximum above the background, degrees (None: wider than the window).
    pub fwhm_deg: Option<f64>,
}

/// What one incidence shows.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Features {
    /// Sample orientation, degrees.
    pub orientation_deg: f64,
    /// θi, degrees.
    pub theta_i_deg: f64,
    /// φi, degrees.
    pub phi_i_deg: f64,
    /// Samples in the group.
    pub samples: usize,
    /// Of them, out of the plane of incidence (by more than 0.5°).
    pub out_of_plane: usize,
    /// The retro-reflection peak, if there is one.
    pub retro: Option<Peak>,
    /// The specular lobe, if there is one.
    pub specular: Option<Peak>,
}

impl Features {
    /// One line: the incidence, its samples, its peaks.
    pub fn line(&self) -> String {
        let peak = |p: &Option<Peak>, what: &str, from: &str| match p {
            Some(p) => format!(
                "{what} at θ {:.1}° φ {}° ({:.1}° from {from}), f_r {:.4} sr⁻¹ on {:.4}, FWHM {}",
                p.theta_deg,
                azimuth(p.phi_deg),
                p.offset_deg,
                p.fr,
                p.background,
                p.fwhm_deg
                    .map_or("beyond the window".to_string(), |w| format!("{w:.1}°"))
            ),
            None => format!("no {what}"),
        };
        format!(
            "ψ {:.0}°, θi {:.1}° φi {:.0}°: {} samples ({} out of plane); {}; {}",
            self.orientation_deg,
            self.theta_i_deg,
            self.phi_i_deg,
            self.samples,
            self.out_of_plane,
            peak(&self.retro, "retro peak", "the source"),
            peak(&self.specular, "specular lobe", "the mirror direction")
        )
    }
}

/// An azimuth to 0.1°, 0.0 rather than 360.0.
fn azimuth(phi: f64) -> String {
    let a = format!("{phi:.1}");
    if a == "360.0" { "0.0".into() } else { a }
}

/// Angle between unit vectors, degrees.
fn angle(a: Vec3, b: Vec3) -> f64 {
    a.dot(b).clamp(-1.0, 1.0).acos().to_degrees()
}

/// The median of `v` (None when empty); sorts it.
fn median(v: &mut [f64]) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied()
}

/// The features of every incidence of `data` with enough samples (see the module).
pub fn features(data: &Dataset) -> Vec<Features> {
    use rayon::prelude::*;
    // Two passes, so the samples are listed only for the groups kept: the
    // groups' sizes, from every sample's key sorted side by side (8 bytes a
    // sample for a moment; counted in a hash map, a table of scattered
    // geometries took a cache miss per sample on one core), then the samples
    // of the largest groups.
    const BLOCK: usize = 1 << 16;
    let mut keys: Vec<u64> = data.samples.par_iter().map(key).collect();
    keys.par_sort_unstable();
    let counts = keys.chunk_by(|a, b| a == b).map(|run| (run[0], run.len()));
    let mut sizes: Vec<(u64, usize)> = counts.filter(|(_, n)| *n >= MIN_SAMPLES).collect();
    drop(keys);
    sizes.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    sizes.truncate(MAX_GROUPS);
    sizes.sort_by_key(|(k, _)| *k);
    let mut groups: Vec<Vec<&Sample>> = vec![Vec::new(); sizes.len()];
    if !sizes.is_empty() {
        let found: Vec<Vec<(usize, &Sample)>> = data
            .samples
            .par_chunks(BLOCK)
            .map(|part| {
                part.iter()
                    .filter_map(|s| {
                        let k = key(s);
                        sizes.binary_search_by(|(g, _)| g.cmp(&k)).ok().map(|i| (i, s))
                    })
                    .collect()
            })
            .collect();
        for (i, s) in found.into_iter().flatten() {
            groups[i].push(s);
        }
    }
    groups.iter().map(|g| group(g)).collect()
}

/// The group of a sample, its orientation (0.1°), θi (0.1°) and φi (1°) packed
/// into one number that orders as the three in turn do.
fn key(s: &Sample) -> u64 {
    let (ti, pi) = s.l.to_polar_deg();
    // Orientations within ±360° (the reader's domain), θi within [0, 90].
    let o = ((s.orientation * 10.0).round() as i64 + (1 << 20)).clamp(0, (1 << 24) - 1) as u64;
    let t = ((ti * 10.0).round() as i64).clamp(0, (1 << 16) - 1) as u64;
    let p = (pi.round() as i64).rem_euclid(360) as u64;
    (o << 32) | (t << 16) | p
}

/// The features of one group.
fn group(g: &[&Sample]) -> Features {
    let l = g[0].l;
    let r = Vec3::new(-l.x, -l.y, l.z);
    let (ti, pi) = l.to_polar_deg();
    // The plane of incidence holds the normal and L: its normal is z × L.
    let across = Vec3::new(-l.y, l.x, 0.0);
    let across = if across.norm() > 1e-9 {
        across.normalized()
    } else {
        Vec3::new(0.0, 1.0, 0.0)
    };
    let out_of_plane = g
        .iter()
        .filter(|s| s.v.dot(across).abs() > 0.5f64.to_radians().sin())
        .count();
    // Near normal incidence the source and the mirror direction cannot be told apart.
    let distinct = angle(l, r) >= 2.0 * RETRO_WINDOW_DEG;
    let retro = if distinct {
        let near: Vec<&Sample> = g
            .iter()
            .filter(|s| angle(s.v, l) <= RETRO_WINDOW_DEG)
            .copied()
            .collect();
        let mut ring: Vec<f64> = g
            .iter()
            .filter(|s| (RETRO_WINDOW_DEG..=3.0 * RETRO_WINDOW_DEG).contains(&angle(s.v, l)))
            .map(|s| s.y)
            .collect();
        median(&mut ring).and_then(|b| peak(&near, l, b, 2.0, 0.25, 2.0 * RETRO_WINDOW_DEG, g))
    } else {
        None
    };
    let lobe: Vec<&Sample> = g
        .iter()
        .filter(|s| angle(s.v, r) <= SPECULAR_WINDOW_DEG && (!distinct || angle(s.v, r) < angle(s.v, l)))
        .copied()
        .collect();
    let mut all: Vec<f64> = g.iter().map(|s| s.y).collect();
    all.sort_by(f64::total_cmp);
    let floor = all[all.len() / 10];
    let specular = peak(&lobe, r, floor, 1.5, 1.0, SPECULAR_WINDOW_DEG, &lobe);
    Features {
        orientation_deg: g[0].orientation,
        theta_i_deg: ti,
        phi_i_deg: pi,
        samples: g.len(),
        out_of_plane,
        retro,
        specular,
    }
}

/// The largest f_r of `candidates`, its direction measured from `from`, if it
/// stands at least `factor` times above `background`; its FWHM from rings `ring`
/// degrees wide around it over `around`, out to `window` degrees.
fn peak(
    candidates: &[&Sample],
    from: Vec3,
    background: f64,
    factor: f64,
    ring: f64,
    window: f64,
    around: &[&Sample],
) -> Option<Peak> {
    let best = candidates.iter().max_by(|a, b| a.y.total_cmp(&b.y))?;
    let (d, p) = (best.v, best.y);
    if p < factor * background || p <= 0.0 {
        return None;
    }
    let (theta, phi) = d.to_polar_deg();
    Some(Peak {
        theta_deg: theta,
        phi_deg: phi,
        offset_deg: angle(d, from),
        fr: p,
        background,
        fwhm_deg: fwhm(around, d, p, background, ring, window),
    })
}

/// The full width at half maximum of a peak of `p` at `d` above `background`
/// (see the module), from the samples `around`.
fn fwhm(around: &[&Sample], d: Vec3, p: f64, background: f64, ring: f64, window: f64) -> Option<f64> {
    let half = background + (p - background) / 2.0;
    let rings = (window / ring).ceil() as usize;
    // Per ring: the sum of distances, of f_r, and the count.
    let mut sums = vec![(0.0, 0.0, 0usize); rings];
    for s in around {
        let a = angle(s.v, d);
        if a > 0.0 && a < window {
            let k = ((a / ring) as usize).min(rings - 1);
            sums[k].0 += a;
            sums[k].1 += s.y;
            sums[k].2 += 1;
        }
    }
    let mut prev = (0.0, p);
    for (a, y, n) in sums.into_iter().filter(|r| r.2 > 0) {
        let (a, y) = (a / n as f64, y / n as f64);
        if y < half {
            let t = (prev.1 - half) / (prev.1 - y);
            return Some(2.0 * (prev.0 + t * (a - prev.0)));
        }
        prev = (a, y);
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A grid of views every `step` degrees over the hemisphere, with f_r `f` of the view.
    fn dataset(theta_i: f64, step: f64, f: impl Fn(Vec3) -> f64) -> Dataset {
        let mut samples = Vec::new();
        let l = Vec3::from_polar_deg(theta_i, 0.0);
        let n = (80.0 / step) as i64;
        for a in -n..=n {
            for b in -n..=n {
                let (x, y) = ((a as f64 * step).to_radians(), (b as f64 * step).to_radians());
                let t = x.hypot(y);
                if t.to_degrees() > 80.0 {
                    continue;
                }
                let v = if t > 0.0 {
                    Vec3::new(x / t * t.sin(), y / t * t.sin(), t.cos())
                } else {
                    Vec3::new(0.0, 0.0, 1.0)
                };
                samples.push(Sample {
                    l,
                    v,
                    y: f(v),
                    orientation: 0.0,
                    xyz: None,
                    weight: 1.0,
                });
            }
        }
        Dataset {
            samples,
            ..Dataset::default()
        }
    }

    #[test]
    fn a_gaussian_retro_peak_and_specular_lobe_are_found_with_their_widths() {
        // FWHM = 2.3548 σ: a 3° retro peak, a 20° specular lobe, on a floor of 0.05.
        let l = Vec3::from_polar_deg(30.0, 0.0);
        let r = Vec3::from_polar_deg(30.0, 180.0);
        let g = |v: Vec3, c: Vec3, w: f64| (-0.5 * (angle(v, c) / (w / 2.3548)).powi(2)).exp();
        let data = dataset(30.0, 0.2, |v| 0.05 + 50.0 * g(v, l, 3.0) + 1.0 * g(v, r, 20.0));
        let f = features(&data);
        assert_eq!(f.len(), 1);
        let retro = f[0].retro.unwrap();
        assert!(
            retro.offset_deg < 0.2 && (retro.fwhm_deg.unwrap() - 3.0).abs() < 0.3,
            "{retro:?}"
        );
        let spec = f[0].specular.unwrap();
        assert!(
            spec.offset_deg < 0.3 && (spec.fwhm_deg.unwrap() - 20.0).abs() < 1.5,
            "{spec:?}"
        );
        assert!(f[0].out_of_plane > f[0].samples / 2);
    }

    #[test]
    fn a_lambertian_surface_has_neither_peak() {
        let data = dataset(30.0, 2.0, |_| 0.2);
        let f = features(&data);
        assert!(f[0].retro.is_none() && f[0].specular.is_none(), "{f:?}");
    }
}

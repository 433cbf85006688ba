//! The measurement's uncertainty budget: each systematic source of error with
//! its standard uncertainty (k = 1), and how it would change the data.
//!
//! A systematic effect is the same for every point of a session (one white
//! standard, one detector, one home position), so resampling the points (the
//! bootstrap) cannot see it. Each source here is a quantity ξ of zero mean and
//! standard deviation `u`; [`Source::perturb`] gives the data a session would
//! hold had ξ taken a given value, which [`super::uncertainty`] propagates to
//! the fitted parameters by Monte Carlo. The defaults are GSP-SIM's
//! documented specifications (README, "Uncertainty budget").

use serde::{Deserialize, Serialize};

use super::Sample;
use crate::brdf::Geom;
use crate::brdf::cone::Cones;
use crate::brdf::models::{Model, eval_pairs};
use crate::domain::{Interval, OutOfDomain, Validate};
use crate::units::Vec3;

/// The standard uncertainties of the measurement's systematic sources.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Budget {
    /// Relative standard uncertainty of the white standard's certified
    /// reflectance: every β scales with it.
    pub white_calibration: f64,
    /// Standard uncertainty of the detector's relative non-linearity at full
    /// scale (uncorrected): a reading of fraction c of full scale is c·(1 − ξc).
    pub nonlinearity: f64,
    /// Level of the white reference at normal incidence, as a fraction of full
    /// scale, where the non-linearity acts; the sample reading is taken at the
    /// same exposure, so it sits at β/β_white of that level times cos θi.
    pub white_level: f64,
    /// Standard uncertainty of stray light, as a fraction of the white signal
    /// (uncorrected: the dark reference is taken with the shutter closed).
    pub stray: f64,
    /// Standard uncertainty of each axis's zero (incidence arm, detector arm,
    /// sample rotation), degrees: the home switch's repeatability.
    pub zero_deg: [f64; 3],
    /// Half-angle of the detector's acceptance cone, degrees. The fit models a
    /// point, so the cone's effect on the fitted model is counted at its whole size.
    pub aperture_deg: f64,
    /// Half-angle of the source's divergence, degrees, counted with the aperture.
    pub divergence_deg: f64,
    /// Relative standard uncertainty of the lamp's level between a white
    /// reference and the points it serves (warm-up and drift over the white's
    /// recheck interval); independent from one reference to the next, which
    /// here is one per incidence and orientation.
    pub lamp: f64,
    /// Monte Carlo draws of the systematic sources.
    pub draws: usize,
}

impl Default for Budget {
    fn default() -> Self {
        Budget {
            white_calibration: 0.005,
            nonlinearity: 0.01,
            white_level: 0.6,
            stray: 0.0005,
            zero_deg: [0.02, 0.02, 0.02],
            aperture_deg: 1.0,
            divergence_deg: 0.5,
            lamp: 0.001,
            draws: 200,
        }
    }
}

/// Monte Carlo draws a budget may ask for.
pub const DRAWS: std::ops::RangeInclusive<usize> = 10..=100_000;

impl Validate for Budget {
    /// Each uncertainty a finite number no larger than a working instrument's
    /// could be (10 % for the photometric ones, 1° for the zeros), the cones
    /// within 5°, and the draws within [`DRAWS`].
    fn validate(&self) -> Result<(), OutOfDomain> {
        let relative = Interval::closed(0.0, 0.1);
        relative.check("white_calibration", self.white_calibration)?;
        relative.check("nonlinearity", self.nonlinearity)?;
        Interval::above(0.0, 1.0).check("white_level", self.white_level)?;
        relative.check("stray", self.stray)?;
        Interval::closed(0.0, 1.0).check_all("zero_deg", &self.zero_deg)?;
        Interval::closed(0.0, 5.0).check("aperture_deg", self.aperture_deg)?;
        Interval::closed(0.0, 5.0).check("divergence_deg", self.divergence_deg)?;
        relative.check("lamp", self.lamp)?;
        if !DRAWS.contains(&self.draws) {
            return Err(OutOfDomain::new(
                "draws",
                format!(
                    "must be a whole number in {}–{}, not {}",
                    DRAWS.start(),
                    DRAWS.end(),
                    self.draws
                ),
            ));
        }
        Ok(())
    }
}

/// One systematic source.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Source {
    /// The white standard's certificate.
    WhiteCalibration,
    /// The detector's non-linearity.
    Nonlinearity,
    /// Stray light.
    Stray,
    /// The incidence arm's zero.
    ZeroIncidence,
    /// The detector arm's zero.
    ZeroDetector,
    /// The rotation stage's zero.
    ZeroRotation,
    /// The finite aperture and divergence.
    Aperture,
    /// The lamp's change since each white reference.
    Lamp,
}

impl Source {
    /// Every source, in the order reports list them.
    pub const ALL: [Source; 8] = [
        Source::WhiteCalibration,
        Source::Nonlinearity,
        Source::Stray,
        Source::ZeroIncidence,
        Source::ZeroDetector,
        Source::ZeroRotation,
        Source::Aperture,
        Source::Lamp,
    ];

    /// Its name in reports and `summary.toml`.
    pub fn name(self) -> &'static str {
        match self {
            Source::WhiteCalibration => "white-calibration",
            Source::Nonlinearity => "nonlinearity",
            Source::Stray => "stray",
            Source::ZeroIncidence => "zero-incidence",
            Source::ZeroDetector => "zero-detector",
            Source::ZeroRotation => "zero-rotation",
            Source::Aperture => "aperture",
            Source::Lamp => "lamp",
        }
    }

    /// Whether it turns the directions (an axis zero) rather than changing the values.
    pub fn turns_directions(self) -> bool {
        matches!(
            self,
            Source::ZeroIncidence | Source::ZeroDetector | Source::ZeroRotation
        )
    }

    /// Whether its quantity takes its own value for each white reference (the
    /// lamp), rather than one for the whole session.
    pub fn per_reference(self) -> bool {
        self == Source::Lamp
    }

    /// Its standard uncertainty in `b` (the aperture's ξ is a fraction of its
    /// effect: 1, the whole of it).
    pub fn sigma(self, b: &Budget) -> f64 {
        match self {
            Source::WhiteCalibration => b.white_calibration,
            Source::Nonlinearity => b.nonlinearity,
            Source::Stray => b.stray,
            Source::ZeroIncidence => b.zero_deg[0],
            Source::ZeroDetector => b.zero_deg[1],
            Source::ZeroRotation => b.zero_deg[2],
            Source::Lamp => b.lamp,
            Source::Aperture => {
                if b.aperture_deg > 0.0 || b.divergence_deg > 0.0 {
                    1.0
                } else {
                    0.0
                }
            }
        }
    }
}

/// The arm axis in the sample frame at `orientation`: the lab's y axis, about
/// which the incidence and detector arms turn.
fn arm_axis(orientation: f64) -> Vec3 {
    Vec3::new(0.0, 1.0, 0.0).rotate_z(-orientation)
}

/// `d` turned by `deg` about the unit axis `a` (Rodrigues).
fn turn(d: Vec3, a: Vec3, deg: f64) -> Vec3 {
    let (s, c) = deg.to_radians().sin_cos();
    d.scale(c).plus(a.cross(d).scale(s)).plus(a.scale(a.dot(d) * (1.0 - c)))
}

/// What a source needs of the fitted model: the cone-averaged f_r at each
/// sample (for the aperture), computed once.
pub struct Context {
    /// Mean of the fitted f_r over the instrument's cones, per sample, less its point value.
    pub cone_effect: Vec<f64>,
    /// The white reference each sample is taken against (its incidence and
    /// orientation), numbered from 0.
    pub reference: Vec<usize>,
    /// How many references there are.
    pub references: usize,
    /// The budget the context was made for.
    pub budget: Budget,
}

/// Samples whose cone pairs are evaluated together: 49 pairs each, so a chunk's
/// geometry (about 100 kB) stays in cache while a model's per-call set-up is
/// still shared by hundreds of pairs.
const CONE_CHUNK: usize = 16;

impl Context {
    /// The cone effect of model `m` at `p` on `data` under `b`'s cones.
    pub fn new(m: &dyn Model, p: &[f64], data: &[Sample], b: &Budget) -> Context {
        let cones = Cones::new(b.divergence_deg, b.aperture_deg);
        let weights: Vec<f64> = cones
            .pairs(Vec3::new(0.0, 0.0, 1.0), Vec3::new(0.0, 0.0, 1.0))
            .map(|q| q.2)
            .collect();
        let needs = m.needs();
        let mut geoms = Vec::with_capacity(CONE_CHUNK * cones.len());
        let mut around = Vec::new();
        let mut cone_effect = Vec::with_capacity(data.len());
        for part in data.chunks(CONE_CHUNK) {
            geoms.resize(part.len() * weights.len(), Geom::ZERO);
            let mut slots = geoms.iter_mut();
            for s in part {
                cones.each_pair(s.l, s.v, |l, v, _| {
                    if let Some(g) = slots.next() {
                        g.set(l, v, needs);
                    }
                });
            }
            around.resize(geoms.len(), 0.0);
            m.eval_batch(p, &geoms, &mut around);
            let at = eval_pairs(m, p, part.iter().map(|s| (s.l, s.v)));
            cone_effect.extend(
                around
                    .chunks(weights.len())
                    .zip(at)
                    .map(|(f, at)| f.iter().zip(&weights).map(|(f, w)| f * w).sum::<f64>() - at),
            );
        }
        let mut keys: rustc_hash::FxHashMap<(i64, i64), usize> = rustc_hash::FxHashMap::default();
        let reference = data
            .iter()
            .map(|s| {
                let next = keys.len();
                *keys.entry(super::subsample::stratum(s)).or_insert(next)
            })
            .collect();
        Context {
            cone_effect,
            reference,
            references: keys.len(),
            budget: b.clone(),
        }
    }
}

impl Source {
    /// The sample `s` (index `i` of the data) as it would read had this source's
    /// quantity been `xi` rather than 0 (for a per-reference source, the value
    /// at `s`'s reference): its value, or its geometry, changed.
    pub fn perturb(self, s: &Sample, i: usize, xi: f64, ctx: &Context) -> Sample {
        let b = &ctx.budget;
        let pi = std::f64::consts::PI;
        let mut out = *s;
        let scale = |out: &mut Sample, k: f64| {
            out.y *= k;
            out.xyz = s.xyz.map(|v| v.map(|c| c * k));
        };
        match self {
            Source::WhiteCalibration | Source::Lamp => scale(&mut out, 1.0 + xi),
            Source::Nonlinearity => {
                // Sample and white at one exposure: the white at level ℓ·cos θi, the
                // sample at β/β_white of it (β_white ≈ 1); their compressions differ.
                let level = b.white_level * s.l.z.max(0.0);
                scale(&mut out, 1.0 + xi * level * (1.0 - pi * s.y));
            }
            Source::Stray => {
                // β_meas = (β + ξ)/(1 + ξ) with β_white ≈ 1.
                let k = 1.0 / (1.0 + xi);
                out.y = (s.y + xi / pi) * k;
                out.xyz = s.xyz.map(|v| v.map(|c| (c + xi / pi) * k));
            }
            // Had the arm stood ξ further, the value belongs to the turned direction
            // (the lab's incidence turns l by −ξ about y, the detector v by +ξ).
            Source::ZeroIncidence => out.l = turn(s.l, arm_axis(s.orientation), -xi),
            Source::ZeroDetector => out.v = turn(s.v, arm_axis(s.orientation), xi),
            Source::ZeroRotation => {
                out.l = s.l.rotate_z(-xi);
                out.v = s.v.rotate_z(-xi);
            }
            Source::Aperture => {
                let d = xi * ctx.cone_effect[i];
                out.y = (s.y - d).max(0.0);
                let k = out.y / s.y.max(f64::MIN_POSITIVE);
                out.xyz = s.xyz.map(|v| v.map(|c| c * k));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::units::sample_directions;

    #[test]
    fn a_zero_error_turns_the_directions_as_the_axes_would() {
        let ctx = Context {
            cone_effect: vec![0.0],
            reference: vec![0],
            references: 1,
            budget: Budget::default(),
        };
        for o in [0.0, 45.0, 90.0] {
            let (l, v) = sample_directions(30.0, 20.0, 0.0, o);
            let s = Sample {
                l,
                v,
                y: 0.3,
                orientation: o,
                xyz: None,
                weight: 1.0,
            };
            let (l2, v2) = sample_directions(30.1, 20.0, 0.0, o);
            let (l3, v3) = sample_directions(30.0, 20.1, 0.0, o);
            let (l4, v4) = sample_directions(30.0, 20.0, 0.0, o + 0.1);
            let close = |a: Vec3, b: Vec3| a.plus(b.scale(-1.0)).norm() < 1e-12;
            let p = Source::ZeroIncidence.perturb(&s, 0, 0.1, &ctx);
            assert!(close(p.l, l2) && close(p.v, v2), "incidence at ψ {o}");
            let p = Source::ZeroDetector.perturb(&s, 0, 0.1, &ctx);
            assert!(close(p.l, l3) && close(p.v, v3), "detector at ψ {o}");
            let p = Source::ZeroRotation.perturb(&s, 0, 0.1, &ctx);
            assert!(close(p.l, l4) && close(p.v, v4), "rotation at ψ {o}");
        }
    }

    #[test]
    fn photometric_sources_change_the_value_as_their_formulas_say() {
        let ctx = Context {
            cone_effect: vec![0.01],
            reference: vec![0],
            references: 1,
            budget: Budget::default(),
        };
        let s = Sample {
            l: Vec3::new(0.0, 0.0, 1.0),
            v: Vec3::from_polar_deg(30.0, 0.0),
            y: 0.1,
            orientation: 0.0,
            weight: 1.0,
            xyz: Some([0.1, 0.1, 0.1]),
        };
        let y = |src: Source, xi: f64| src.perturb(&s, 0, xi, &ctx).y;
        assert!((y(Source::WhiteCalibration, 0.01) - 0.101).abs() < 1e-15);
        let nl = 0.1 * (1.0 + 0.01 * 0.6 * (1.0 - std::f64::consts::PI * 0.1));
        assert!((y(Source::Nonlinearity, 0.01) - nl).abs() < 1e-15);
        let stray = (0.1 + 0.001 / std::f64::consts::PI) / 1.001;
        assert!((y(Source::Stray, 0.001) - stray).abs() < 1e-15);
        assert!((y(Source::Aperture, 1.0) - 0.09).abs() < 1e-15);
        assert_eq!(
            Source::WhiteCalibration.perturb(&s, 0, 0.01, &ctx).xyz,
            Some([0.101; 3])
        );
    }
}

//! Lamp, sample, white standard and detector: from a pose and exposure to raw counts.
//!
//! counts = offset + NL(signal + stray + dark) + noise, where the signal is
//! K·R(λ)·L(t)·cos θi·β(λ)·t·gain, β is π f_r of the sample (or β_w of the
//! white standard), R the halogen-times-silicon system response, and NL the
//! detector's 1 % full-scale non-linearity. Each scan draws exactly 42
//! normals (flicker plus one per channel) whatever happens, so the physics
//! stream stays aligned run to run.
//!
//! The sample's f_r is not taken at one pair of directions: the detector
//! averages it over its acceptance cone (`detector.aperture_deg`) and the beam
//! arrives over a cone of directions (`lamp.divergence_deg`), both integrated by
//! a fixed 7-point disc quadrature each (`docs/cloth.md` §4), so measured curves
//! are slightly smoother than the model, as a real instrument's are. The white
//! standard is nearly Lambertian, so its β is taken at the nominal pose.

use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::config::{DetectorConfig, LampConfig, SampleConfig};
use crate::brdf::cloth::{Fabric, Parts, SampledFabric, preset_albedo_spectra};
use crate::brdf::cone::Cones;
use crate::brdf::{Brdf, PtfeWhite, SilkWard, WardAniso};
use crate::protocol::command::HolderSlot;
use crate::units::{Vec3, sample_directions};

/// First channel, nm.
pub const WL_FIRST: f64 = 380.0;
/// Channel spacing, nm.
pub const WL_STEP: f64 = 10.0;
/// Number of channels.
pub const CHANNELS: usize = 41;
/// Full scale of the 16-bit converter.
pub const FULL_SCALE: u32 = 65_535;

/// Wavelength of channel `i`, nm.
pub fn wavelength(i: usize) -> f64 {
    WL_FIRST + WL_STEP * i as f64
}

/// Attenuation of gain range `r`: ×1, ×1/10, ×1/100.
pub fn range_gain(r: u8) -> f64 {
    10f64.powi(-i32::from(r))
}

/// What one scan sees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Exposure {
    /// Integration time, ms.
    pub int_ms: f64,
    /// Averages.
    pub avg: u32,
    /// Gain range.
    pub range: u8,
    /// Light reaches the detector.
    pub shutter_open: bool,
    /// Which surface is in the beam.
    pub holder: HolderSlot,
    /// Relative lamp output (0 when off or failed), flicker excluded.
    pub lamp: f64,
    /// Detector temperature, °C.
    pub temp_c: f64,
    /// True pose (inc, rcv, tilt, rot), degrees.
    pub pose: [f64; 4],
}

/// A simulated spectrum.
#[derive(Debug, Clone, PartialEq)]
pub struct Spectrum {
    /// Counts per channel (averaged, rounded).
    pub counts: Vec<u32>,
    /// Channels at full scale.
    pub saturated: u32,
}

/// The optical chain.
#[derive(Debug, Clone)]
pub struct Optics {
    lamp: LampConfig,
    det: DetectorConfig,
    sample: Sample,
    /// Source and detector directions of the quadrature around a nominal pair, with weights.
    quadrature: Cones,
    white: PtfeWhite,
    response: [f64; CHANNELS],
}

/// The sample's reflectance model: f_r split into an uncoloured part and parts
/// linear in two spectral albedos ([`Parts`]), and those albedos' spectra.
#[derive(Debug, Clone)]
enum Sample {
    /// `silk-ward`: its lobe uncoloured, its shaped diffuse term times ρd(λ).
    SilkWard { model: SilkWard, rho_d: Vec<[f64; 2]> },
    /// A woven fabric: surface reflection uncoloured, each thread set's volume term times A_j(λ).
    Fabric {
        fabric: Box<SampledFabric>,
        albedo: [Vec<[f64; 2]>; 2],
    },
}

impl Sample {
    /// The parts of f_r at each pair of directions (the fabric's in one batch).
    fn parts_of(&self, pairs: &[(Vec3, Vec3)]) -> Vec<Parts> {
        match self {
            Sample::SilkWard { model, .. } => pairs
                .iter()
                .map(|&(l, v)| Parts {
                    surface: model.eval(l, v),
                    volume: [model.diffuse(1.0, l, v), 0.0],
                })
                .collect(),
            Sample::Fabric { fabric, .. } => fabric.parts_of(pairs.iter().copied()),
        }
    }

    fn albedos(&self, nm: f64) -> [f64; 2] {
        match self {
            Sample::SilkWard { rho_d, .. } => [interpolate(rho_d, nm), 0.0],
            Sample::Fabric { albedo, .. } => [interpolate(&albedo[0], nm), interpolate(&albedo[1], nm)],
        }
    }
}

/// β of what is in the beam at one pose, to be read at any wavelength: the
/// geometry (and its quadrature) is evaluated once.
#[derive(Debug, Clone)]
pub struct BeamBeta<'a> {
    optics: &'a Optics,
    holder: HolderSlot,
    pose: [f64; 4],
    parts: Parts,
}

impl BeamBeta<'_> {
    /// Radiance factor β at `nm`.
    pub fn at(&self, nm: f64) -> f64 {
        match self.holder {
            HolderSlot::White => {
                (1.0 + self.optics.det.white_error) * self.optics.white.beta(nm, self.pose[0], self.pose[1])
            }
            HolderSlot::Sample => std::f64::consts::PI * self.parts.with_albedos(self.optics.sample.albedos(nm)),
        }
    }
}

/// Planck's law at `nm` and temperature `t` (K), in relative units.
pub fn planck(nm: f64, t: f64) -> f64 {
    nm.powi(-5) / ((1.438_777e7 / (nm * t)).exp() - 1.0)
}

/// Linear interpolation in a table of (x, y) rows sorted by x, flat beyond its ends.
pub fn interpolate(table: &[[f64; 2]], x: f64) -> f64 {
    match table {
        [] => 0.0,
        [only] => only[1],
        _ => {
            let i = table.partition_point(|p| p[0] < x).clamp(1, table.len() - 1);
            let (a, b) = (table[i - 1], table[i]);
            let f = ((x - a[0]) / (b[0] - a[0])).clamp(0.0, 1.0);
            a[1] + (b[1] - a[1]) * f
        }
    }
}

impl Optics {
    /// The chain described by the configuration.
    pub fn new(lamp: &LampConfig, det: &DetectorConfig, sample: &SampleConfig) -> Self {
        let mut response = [0.0; CHANNELS];
        for (i, r) in response.iter_mut().enumerate() {
            let nm = wavelength(i);
            let silicon = (-((nm - 650.0) / 260.0).powi(2)).exp();
            *r = planck(nm, lamp.color_temp_k) * silicon;
        }
        let peak = response.iter().copied().fold(0.0, f64::max);
        for r in &mut response {
            *r /= peak;
        }
        let name = sample.model.name();
        let fabric = Fabric::preset(name).zip(preset_albedo_spectra(name));
        let sample = match fabric {
            Some((fabric, spectra)) => Sample::Fabric {
                fabric: Box::new(fabric.sampled()),
                albedo: spectra.map(|s| s.to_vec()),
            },
            None => Sample::SilkWard {
                model: SilkWard {
                    rho_d: 0.0,
                    k: sample.k,
                    c_r: sample.c_r,
                    w_r: sample.w_r,
                    lobe: WardAniso {
                        rho_d: 0.0,
                        rho_s: sample.rho_s,
                        alpha_x: sample.alpha_x,
                        alpha_y: sample.alpha_y,
                        phi0_deg: sample.phi0_deg,
                    },
                },
                rho_d: sample.rho_d.clone(),
            },
        };
        Optics {
            lamp: lamp.clone(),
            det: det.clone(),
            sample,
            quadrature: Cones::new(lamp.divergence_deg, det.aperture_deg),
            white: PtfeWhite::DEFAULT,
            response,
        }
    }

    /// The lamp's settings.
    pub fn lamp(&self) -> &LampConfig {
        &self.lamp
    }

    /// Relative lamp output `t` seconds after it was switched on.
    pub fn lamp_level(&self, t: f64) -> f64 {
        let warm = 1.0 - self.lamp.warmup_depth * (-t / self.lamp.warmup_tau_s).exp();
        warm * (1.0 + self.lamp.drift_per_hour * t / 3600.0)
    }

    /// Detector temperature `t` seconds after power-on.
    pub fn temperature(&self, t: f64) -> f64 {
        self.det.temp_start_c + self.det.temp_rise_c * (1.0 - (-t / 1800.0).exp())
    }

    /// Radiance factor β of what is in the beam, at channel `i`.
    pub fn beta(&self, holder: HolderSlot, i: usize, pose: [f64; 4]) -> f64 {
        self.beam(holder, pose).at(wavelength(i))
    }

    /// Radiance factor β of what is in the beam, at `nm` (any wavelength).
    pub fn beta_nm(&self, holder: HolderSlot, nm: f64, pose: [f64; 4]) -> f64 {
        self.beam(holder, pose).at(nm)
    }

    /// What is in the beam at `pose`, its geometry evaluated once for a whole spectrum.
    pub fn beam(&self, holder: HolderSlot, pose: [f64; 4]) -> BeamBeta<'_> {
        let parts = match holder {
            HolderSlot::White => Parts::default(),
            HolderSlot::Sample => {
                let (l, v) = sample_directions(pose[0], pose[1], pose[2], pose[3]);
                let (pairs, weights): (Vec<_>, Vec<_>) =
                    self.quadrature.pairs(l, v).map(|(l, v, w)| ((l, v), w)).unzip();
                let mut sum = Parts::default();
                for (p, w) in self.sample.parts_of(&pairs).iter().zip(weights) {
                    sum.surface += w * p.surface;
                    sum.volume[0] += w * p.volume[0];
                    sum.volume[1] += w * p.volume[1];
                }
                sum
            }
        };
        BeamBeta {
            optics: self,
            holder,
            pose,
            parts,
        }
    }

    /// Simulates one scan, drawing from `rng` (the physics stream).
    pub fn scan(&self, e: &Exposure, rng: &mut ChaCha8Rng) -> Spectrum {
        let flicker: f64 = StandardNormal.sample(rng);
        let t_s = e.int_ms / 1000.0;
        let gain = range_gain(e.range);
        let cos_i = e.pose[0].to_radians().cos().max(0.0);
        let light = if e.shutter_open {
            e.lamp * (1.0 + self.lamp.flicker * flicker)
        } else {
            0.0
        };
        let k = self.det.white_peak_counts_per_s * t_s * gain * cos_i * light;
        let dark = self.det.dark_rate * 2f64.powf((e.temp_c - 25.0) / self.det.dark_doubling_c) * t_s;
        let mut counts = Vec::with_capacity(CHANNELS);
        let mut saturated = 0;
        let beam = self.beam(e.holder, e.pose);
        for i in 0..CHANNELS {
            let z: f64 = StandardNormal.sample(rng);
            let r = self.response[i];
            let signal = k * r * beam.at(wavelength(i));
            let stray = self.det.stray * k * r * self.white.beta(wavelength(i), 0.0, 0.0);
            let c = signal + stray + dark;
            let c = c * (1.0 - self.det.nonlinearity * c / f64::from(FULL_SCALE));
            let shot_var = c.max(0.0) / self.det.electrons_per_count;
            let sigma = ((shot_var + self.det.read_noise.powi(2)) / f64::from(e.avg.max(1))).sqrt();
            let value = self.det.offset + c;
            if value >= f64::from(FULL_SCALE) {
                saturated += 1;
                counts.push(FULL_SCALE);
            } else {
                counts.push((value + sigma * z).round().clamp(0.0, f64::from(FULL_SCALE)) as u32);
            }
        }
        Spectrum { counts, saturated }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn optics() -> Optics {
        Optics::new(
            &LampConfig::default(),
            &DetectorConfig::default(),
            &SampleConfig::default(),
        )
    }

    fn exposure(holder: HolderSlot, shutter_open: bool) -> Exposure {
        Exposure {
            int_ms: 100.0,
            avg: 1,
            range: 0,
            shutter_open,
            holder,
            lamp: 1.0,
            temp_c: 25.0,
            pose: [45.0, 0.0, 0.0, 0.0],
        }
    }

    #[test]
    fn white_over_dark_tracks_the_system_response() {
        let o = optics();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let w = o.scan(&exposure(HolderSlot::White, true), &mut rng);
        let d = o.scan(&exposure(HolderSlot::White, false), &mut rng);
        assert_eq!(w.saturated, 0);
        let peak = (0..CHANNELS).map(|i| w.counts[i] - d.counts[i]).max().unwrap();
        // 400 000 counts/s · 0.1 s · cos 45° · β_w ≈ 27 600, less 1 % non-linearity.
        assert!((26_000..28_500).contains(&peak), "{peak}");
        assert!(d.counts.iter().all(|c| (1450..1560).contains(c)), "{:?}", d.counts);
    }

    #[test]
    fn long_exposures_saturate() {
        let o = optics();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut e = exposure(HolderSlot::White, true);
        e.int_ms = 1000.0;
        assert!(o.scan(&e, &mut rng).saturated > 0);
    }

    #[test]
    fn lamp_warms_up_then_drifts_down() {
        let o = optics();
        assert!((o.lamp_level(0.0) - 0.95).abs() < 1e-12);
        assert!(o.lamp_level(900.0) > 0.997);
        assert!(o.lamp_level(7200.0) < o.lamp_level(3600.0));
    }
}

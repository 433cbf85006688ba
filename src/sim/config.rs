//! Settings of the simulated instrument (`config/sim.toml`); every field has the brief's default.

use serde::{Deserialize, Serialize};

use super::motion::TRAVEL;
use crate::brdf::models::{Model, SilkWardModel};
use crate::domain::{AGE_S, DURATION_MS, Interval, OCCLUSION_MIN_DEG, OutOfDomain, Validate, check_axis_dynamics};

/// The whole simulator configuration.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Seed of the physics and fault streams.
    pub seed: u64,
    /// What `get id` answers.
    pub identity: IdentityConfig,
    /// Axes.
    pub motion: MotionConfig,
    /// Halogen source.
    pub lamp: LampConfig,
    /// Spectrometer detector.
    pub detector: DetectorConfig,
    /// The sample under test.
    pub sample: SampleConfig,
    /// Injected faults.
    pub faults: FaultConfig,
    /// The serial link.
    pub link: LinkConfig,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            seed: 1,
            identity: IdentityConfig::default(),
            motion: MotionConfig::default(),
            lamp: LampConfig::default(),
            detector: DetectorConfig::default(),
            sample: SampleConfig::default(),
            faults: FaultConfig::default(),
            link: LinkConfig::default(),
        }
    }
}

/// The serial link between host and instrument.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkConfig {
    /// Baud rate (8N1: ten bit times a byte) at which the instrument's
    /// replies cross the link, and after which a host's line counts as
    /// heard; 0 delivers every byte at once.
    pub baud: u32,
}

impl Default for LinkConfig {
    /// An ideal link: the golden sessions and the tests that hold measured
    /// values to a clean run's were recorded on one; `baud = 38400` is GSP
    /// ASCII v1's default rate.
    fn default() -> Self {
        LinkConfig { baud: 0 }
    }
}

/// Identity strings.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct IdentityConfig {
    /// Model.
    pub model: String,
    /// Firmware version.
    pub version: String,
    /// Serial number.
    pub serial: String,
}

impl Default for IdentityConfig {
    fn default() -> Self {
        IdentityConfig {
            model: "GSP-SIM".into(),
            version: "1.0.0".into(),
            serial: "SN0001".into(),
        }
    }
}

/// Axis dynamics and geometry limits.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotionConfig {
    /// Arm (inc, rcv, tilt) top speed, °/s.
    pub arm_speed_dps: f64,
    /// Arm acceleration, °/s².
    pub arm_accel_dps2: f64,
    /// Rotation stage top speed, °/s.
    pub rot_speed_dps: f64,
    /// Rotation stage acceleration, °/s².
    pub rot_accel_dps2: f64,
    /// Arm settle time, ms.
    pub arm_settle_ms: f64,
    /// Rotation settle time, ms.
    pub rot_settle_ms: f64,
    /// Standard deviation of the read-back error, degrees.
    pub readback_sigma_deg: f64,
    /// How far each axis (inc, rcv, tilt, rot) physically stands from where it
    /// reports, degrees: the error of its home switch, the same for the whole
    /// session. The optics see the physical pose; the wire reports the nominal one.
    pub zero_error_deg: [f64; 4],
    /// Closest the detector may come to the source, degrees (3–10).
    pub occlusion_min_deg: f64,
    /// Where the axes are at power-on (inc, rcv, tilt, rot), degrees.
    pub power_on: [f64; 4],
}

impl Default for MotionConfig {
    fn default() -> Self {
        use crate::units::nominal as n;
        MotionConfig {
            arm_speed_dps: n::ARM_SPEED_DPS,
            arm_accel_dps2: n::ARM_ACCEL_DPS2,
            rot_speed_dps: n::ROT_SPEED_DPS,
            rot_accel_dps2: n::ROT_ACCEL_DPS2,
            arm_settle_ms: n::ARM_SETTLE_MS,
            rot_settle_ms: n::ROT_SETTLE_MS,
            readback_sigma_deg: 0.007,
            zero_error_deg: [0.0; 4],
            occlusion_min_deg: 5.0,
            power_on: [12.0, 40.0, 0.0, 123.0],
        }
    }
}

/// Lamp warm-up and drift.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct LampConfig {
    /// Seconds after `lamp on` until the lamp reports READY.
    pub warmup_s: f64,
    /// Time constant of L(t) = 1 − depth·e^(−t/τ), s.
    pub warmup_tau_s: f64,
    /// Depth of the warm-up deficit.
    pub warmup_depth: f64,
    /// Relative drift per hour once warm (negative: dimming).
    pub drift_per_hour: f64,
    /// Relative RMS flicker from one scan to the next.
    pub flicker: f64,
    /// Colour temperature of the halogen filament, K.
    pub color_temp_k: f64,
    /// Half-angle of the beam's divergence, degrees (0: a collimated beam).
    pub divergence_deg: f64,
}

impl Default for LampConfig {
    fn default() -> Self {
        LampConfig {
            warmup_s: 900.0,
            warmup_tau_s: 300.0,
            warmup_depth: 0.05,
            drift_per_hour: -0.002,
            flicker: 0.0005,
            color_temp_k: 3000.0,
            divergence_deg: 0.5,
        }
    }
}

/// Detector noise and response.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct DetectorConfig {
    /// Photo-electrons per count (shot noise).
    pub electrons_per_count: f64,
    /// Read noise, counts RMS.
    pub read_noise: f64,
    /// Dark current at 25 °C, counts/s.
    pub dark_rate: f64,
    /// Dark current doubles every this many °C.
    pub dark_doubling_c: f64,
    /// Electronic offset, counts.
    pub offset: f64,
    /// Relative non-linearity at full scale.
    pub nonlinearity: f64,
    /// Stray light as a fraction of the white signal.
    pub stray: f64,
    /// Peak white signal at normal incidence, range ×1, counts/s.
    pub white_peak_counts_per_s: f64,
    /// Readout time per exposure, ms.
    pub readout_ms: f64,
    /// Detector temperature at power-on, °C.
    pub temp_start_c: f64,
    /// Warming of the detector over the first hour, °C (exponential, τ = 30 min).
    pub temp_rise_c: f64,
    /// Darks older than this (instrument seconds) are flagged `WD`.
    pub dark_max_age_s: f64,
    /// Half-angle of the detector's acceptance cone, degrees (0: a point).
    pub aperture_deg: f64,
    /// Relative error of the white standard's certificate: the simulated tile
    /// reflects (1 + this) times the reflectance the host calibrates with.
    pub white_error: f64,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        DetectorConfig {
            electrons_per_count: 4.0,
            read_noise: 8.0,
            dark_rate: 20.0,
            dark_doubling_c: 6.0,
            offset: 1500.0,
            nonlinearity: 0.01,
            stray: 0.0005,
            white_peak_counts_per_s: 400_000.0,
            readout_ms: crate::units::nominal::READOUT_MS,
            temp_start_c: 25.0,
            temp_rise_c: 1.2,
            dark_max_age_s: 1800.0,
            aperture_deg: 1.0,
            white_error: 0.0,
        }
    }
}

/// What the simulated sample is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum SampleModel {
    /// Silk crêpe de chine, the Sadeghi microcylinder fabric of `docs/cloth.md`.
    #[default]
    SilkCrepeDeChine,
    /// Silk shot, the same model with its measured parameters.
    SilkShot,
    /// Linen plain weave.
    LinenPlain,
    /// Polyester satin charmeuse.
    PolyesterSatinCharmeuse,
    /// `silk-ward` (`docs/models.md` §5) with the `[sample]` parameters: one of the
    /// fitted models, so a fit of it can be checked against the truth.
    SilkWard,
}

impl SampleModel {
    /// The name a configuration gives it (a fabric's is its preset's).
    pub fn name(self) -> &'static str {
        match self {
            SampleModel::SilkCrepeDeChine => "silk-crepe-de-chine",
            SampleModel::SilkShot => "silk-shot",
            SampleModel::LinenPlain => "linen-plain",
            SampleModel::PolyesterSatinCharmeuse => "polyester-satin-charmeuse",
            SampleModel::SilkWard => "silk-ward",
        }
    }

    /// Whether it is a woven fabric (a Sadeghi preset) rather than `silk-ward`.
    pub fn is_fabric(self) -> bool {
        self != SampleModel::SilkWard
    }
}

/// The sample: a woven fabric of `docs/cloth.md` (the default, crêpe de chine,
/// with its spectral albedos), or `silk-ward` with its parameters and a spectral diffuse albedo.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct SampleConfig {
    /// Which sample.
    pub model: SampleModel,
    /// `silk-ward`: Minnaert exponent k.
    pub k: f64,
    /// `silk-ward`: retro-reflection strength.
    pub c_r: f64,
    /// `silk-ward`: retro-reflection width.
    pub w_r: f64,
    /// `silk-ward`: specular albedo (spectrally flat: silk's sheen is uncoloured).
    pub rho_s: f64,
    /// `silk-ward`: lobe width along the warp.
    pub alpha_x: f64,
    /// `silk-ward`: lobe width across the warp.
    pub alpha_y: f64,
    /// `silk-ward`: yarn-axis offset from the warp, degrees.
    pub phi0_deg: f64,
    /// `silk-ward`: diffuse albedo ρd(λ) as `[nm, value]` points, linearly interpolated.
    pub rho_d: Vec<[f64; 2]>,
}

impl SampleConfig {
    /// `silk-ward` with the default parameters: the sample whose truth a fit can be checked against.
    pub fn silk_ward() -> SampleConfig {
        SampleConfig {
            model: SampleModel::SilkWard,
            ..SampleConfig::default()
        }
    }
}

impl Default for SampleConfig {
    fn default() -> Self {
        // silk-ward's parameters are a dusty-rose dyed silk whose luminance-weighted ρd
        // is close to the reference 0.5.
        SampleConfig {
            model: SampleModel::default(),
            k: 0.8,
            c_r: 1.5,
            w_r: 0.3,
            rho_s: 0.05,
            alpha_x: 0.15,
            alpha_y: 0.35,
            phi0_deg: 10.0,
            rho_d: vec![
                [380.0, 0.30],
                [450.0, 0.34],
                [500.0, 0.40],
                [550.0, 0.48],
                [600.0, 0.60],
                [650.0, 0.66],
                [700.0, 0.68],
                [780.0, 0.70],
            ],
        }
    }
}

/// Fault kinds the simulator can inject.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// A message is never sent.
    Timeout,
    /// One digit of a message has a bit flipped; its checksum fails.
    Garble,
    /// A message arrives in two pieces.
    Split,
    /// A message is cut short and never completed.
    Truncate,
    /// A message is sent twice.
    Duplicate,
    /// A message is sent after the host's time-out.
    Late,
    /// A host command arrives with a flipped bit (answered `RJ BADCRC`).
    GarbleIn,
    /// The goniometer reboots instead of answering.
    Reset,
    /// A move stops on a limit switch.
    Limit,
    /// The lamp fails at a scan.
    Lamp,
    /// A scan saturates.
    Saturation,
}

/// The name the configuration uses (`garble_in`, `reset`, …).
impl std::fmt::Display for FaultKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            FaultKind::Timeout => "timeout",
            FaultKind::Garble => "garble",
            FaultKind::Split => "split",
            FaultKind::Truncate => "truncate",
            FaultKind::Duplicate => "duplicate",
            FaultKind::Late => "late",
            FaultKind::GarbleIn => "garble_in",
            FaultKind::Reset => "reset",
            FaultKind::Limit => "limit",
            FaultKind::Lamp => "lamp",
            FaultKind::Saturation => "saturation",
        })
    }
}

/// One fault at a fixed place, for deterministic tests and golden transcripts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduledFault {
    /// The n-th opportunity (1-based) of the fault's kind: outgoing message for
    /// wire faults, incoming command for `garble_in` and `reset`, accepted move
    /// for `limit`, accepted scan for `lamp` and `saturation`.
    pub at: u64,
    /// What happens there.
    pub fault: FaultKind,
}

/// Fault rates (probability per opportunity) and schedule; all off by default.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultConfig {
    /// Reply never sent.
    pub timeout: f64,
    /// Bit flipped in a reply.
    pub garble: f64,
    /// Reply in two pieces.
    pub split: f64,
    /// Reply cut short.
    pub truncate: f64,
    /// Reply sent twice.
    pub duplicate: f64,
    /// Reply sent late.
    pub late: f64,
    /// Command corrupted on its way in.
    pub garble_in: f64,
    /// Goniometer reboot per command.
    pub reset: f64,
    /// Limit switch per move.
    pub limit: f64,
    /// Lamp failure per scan.
    pub lamp: f64,
    /// Saturation per scan.
    pub saturation: f64,
    /// Delay of a late reply, ms (longer than the host's time-out).
    pub late_ms: f64,
    /// Gap between the pieces of a split reply, ms.
    pub split_ms: f64,
    /// Faults at fixed places.
    pub schedule: Vec<ScheduledFault>,
}

impl Default for FaultConfig {
    fn default() -> Self {
        FaultConfig {
            timeout: 0.0,
            garble: 0.0,
            split: 0.0,
            truncate: 0.0,
            duplicate: 0.0,
            late: 0.0,
            garble_in: 0.0,
            reset: 0.0,
            limit: 0.0,
            lamp: 0.0,
            saturation: 0.0,
            late_ms: 1500.0,
            split_ms: 20.0,
            schedule: Vec::new(),
        }
    }
}

impl FaultConfig {
    /// Every wire fault (not the physical ones) at the same rate.
    pub fn wire(rate: f64) -> FaultConfig {
        FaultConfig {
            timeout: rate,
            garble: rate,
            split: rate,
            truncate: rate,
            duplicate: rate,
            late: rate,
            garble_in: rate,
            ..FaultConfig::default()
        }
    }
}

impl Validate for SimConfig {
    /// Every setting against its domain: speeds and times an instrument can have,
    /// the sample within `silk-ward`'s bounds, fault rates as probabilities.
    fn validate(&self) -> Result<(), OutOfDomain> {
        let m = &self.motion;
        check_axis_dynamics(
            "motion",
            [
                m.arm_speed_dps,
                m.arm_accel_dps2,
                m.rot_speed_dps,
                m.rot_accel_dps2,
                m.arm_settle_ms,
                m.rot_settle_ms,
            ],
        )?;
        Interval::closed(0.0, 1.0).check("motion.readback_sigma_deg", m.readback_sigma_deg)?;
        for v in m.zero_error_deg {
            Interval::closed(-1.0, 1.0).check("motion.zero_error_deg", v)?;
        }
        OCCLUSION_MIN_DEG.check("motion.occlusion_min_deg", m.occlusion_min_deg)?;
        // The arms within their travel; the rotation is continuous, so one turn either way.
        for (k, v) in m.power_on.iter().enumerate() {
            let (lo, hi) = TRAVEL[k];
            Interval::closed(lo.max(-360.0), hi.min(360.0)).check("motion.power_on", *v)?;
        }
        let l = &self.lamp;
        Interval::closed(0.0, 86_400.0).check("lamp.warmup_s", l.warmup_s)?;
        AGE_S.check("lamp.warmup_tau_s", l.warmup_tau_s)?;
        Interval::PROBABILITY.check("lamp.warmup_depth", l.warmup_depth)?;
        if self.link.baud != 0 {
            // GSP ASCII v1's rates; 0 is an ideal link.
            Interval::closed(9600.0, 115_200.0).check("link.baud", f64::from(self.link.baud))?;
        }
        // ±10 %/h: beyond that the lamp would go dark, or double, within a long sweep.
        Interval::closed(-0.1, 0.1).check("lamp.drift_per_hour", l.drift_per_hour)?;
        Interval::PROBABILITY.check("lamp.flicker", l.flicker)?;
        Interval::closed(1000.0, 10_000.0).check("lamp.color_temp_k", l.color_temp_k)?;
        // A few degrees at most: a wider cone would blur the 3°-wide retro peak away.
        Interval::closed(0.0, 5.0).check("lamp.divergence_deg", l.divergence_deg)?;
        let d = &self.detector;
        Interval::above(0.0, 1e6).check("detector.electrons_per_count", d.electrons_per_count)?;
        let scale = f64::from(super::optics::FULL_SCALE);
        Interval::closed(0.0, scale).check("detector.read_noise", d.read_noise)?;
        Interval::closed(0.0, 1e7).check("detector.dark_rate", d.dark_rate)?;
        // Below half a degree the dark current would overflow within the first hour's warming.
        Interval::closed(0.5, 100.0).check("detector.dark_doubling_c", d.dark_doubling_c)?;
        Interval::closed(0.0, scale).check("detector.offset", d.offset)?;
        Interval::PROBABILITY.check("detector.nonlinearity", d.nonlinearity)?;
        Interval::PROBABILITY.check("detector.stray", d.stray)?;
        Interval::above(0.0, 1e9).check("detector.white_peak_counts_per_s", d.white_peak_counts_per_s)?;
        DURATION_MS.check("detector.readout_ms", d.readout_ms)?;
        Interval::closed(-40.0, 80.0).check("detector.temp_start_c", d.temp_start_c)?;
        Interval::closed(-40.0, 40.0).check("detector.temp_rise_c", d.temp_rise_c)?;
        AGE_S.check("detector.dark_max_age_s", d.dark_max_age_s)?;
        Interval::closed(0.0, 5.0).check("detector.aperture_deg", d.aperture_deg)?;
        // A certificate 10 % off would be a different standard.
        Interval::closed(-0.1, 0.1).check("detector.white_error", d.white_error)?;
        self.sample.validate()?;
        self.faults.validate()
    }
}

impl SampleConfig {
    /// The `silk-ward` parameters within the model's bounds; ρd(λ) a reflectance at
    /// ascending wavelengths of the visible range; and with a fabric, no `silk-ward`
    /// parameter changed (it would be silently ignored).
    fn validate(&self) -> Result<(), OutOfDomain> {
        // silk-ward's scalar parameters, with the defaults a fabric leaves them at.
        let d = SampleConfig::default();
        let given = [
            ("k", self.k, d.k),
            ("c_r", self.c_r, d.c_r),
            ("w_r", self.w_r, d.w_r),
            ("rho_s", self.rho_s, d.rho_s),
            ("alpha_x", self.alpha_x, d.alpha_x),
            ("alpha_y", self.alpha_y, d.alpha_y),
            ("phi0_deg", self.phi0_deg, d.phi0_deg),
        ];
        if self.model.is_fabric() {
            let changed = given.iter().find(|g| g.1 != g.2).map(|g| g.0);
            let changed = changed.or((self.rho_d != d.rho_d).then_some("rho_d"));
            if let Some(name) = changed {
                return Err(OutOfDomain::new(
                    format!("sample.{name}"),
                    format!(
                        "is a silk-ward parameter, and the sample is the fabric {:?}: set model = \"silk-ward\" to use it",
                        self.model.name()
                    ),
                ));
            }
        }
        for (name, v, _) in given {
            if let Some(p) = SilkWardModel.params().iter().find(|p| p.name == name) {
                Interval::closed(p.lo, p.hi).check(&format!("sample.{name}"), v)?;
            }
        }
        if self.rho_d.is_empty() {
            return Err(OutOfDomain::new("sample.rho_d", "no [nm, value] points given"));
        }
        for pair in self.rho_d.windows(2) {
            if pair[1][0] <= pair[0][0] {
                return Err(OutOfDomain::new(
                    "sample.rho_d",
                    format!("wavelengths must ascend: {} nm follows {} nm", pair[1][0], pair[0][0]),
                ));
            }
        }
        for [nm, v] in &self.rho_d {
            Interval::closed(300.0, 1000.0).check("sample.rho_d", *nm)?;
            Interval::PROBABILITY.check("sample.rho_d", *v)?;
        }
        Ok(())
    }
}

impl FaultConfig {
    /// Rates as probabilities, delays up to a minute, scheduled places from 1.
    fn validate(&self) -> Result<(), OutOfDomain> {
        let rates = [
            ("faults.timeout", self.timeout),
            ("faults.garble", self.garble),
            ("faults.split", self.split),
            ("faults.truncate", self.truncate),
            ("faults.duplicate", self.duplicate),
            ("faults.late", self.late),
            ("faults.garble_in", self.garble_in),
            ("faults.reset", self.reset),
            ("faults.limit", self.limit),
            ("faults.lamp", self.lamp),
            ("faults.saturation", self.saturation),
        ];
        for (key, rate) in rates {
            Interval::PROBABILITY.check(key, rate)?;
        }
        DURATION_MS.check("faults.late_ms", self.late_ms)?;
        DURATION_MS.check("faults.split_ms", self.split_ms)?;
        match self.schedule.iter().find(|f| f.at == 0) {
            // Opportunities are counted from 1: a fault at 0 would never happen.
            Some(f) => Err(OutOfDomain::new(
                "faults.schedule",
                format!("{} at 0: places are counted from 1", f.fault),
            )),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_in_their_domains() {
        assert_eq!(SimConfig::default().validate(), Ok(()));
    }

    #[test]
    fn fault_rates_outside_0_1_and_a_sample_beyond_the_model_bounds_are_refused() {
        for (rate, ok) in [(1.5, false), (-0.2, false), (f64::NAN, false), (1.0, true), (0.0, true)] {
            let c = SimConfig {
                faults: FaultConfig::wire(rate),
                ..SimConfig::default()
            };
            assert_eq!(c.validate().is_ok(), ok, "{rate}");
        }
        let mut c = SimConfig::default();
        c.sample.alpha_x = 0.0;
        assert_eq!(c.validate().unwrap_err().key, "sample.alpha_x");
        let mut c = SimConfig::default();
        c.sample.rho_d[3][1] = 5.0;
        assert_eq!(c.validate().unwrap_err().key, "sample.rho_d");
        let mut c = SimConfig::default();
        c.motion.arm_speed_dps = 0.0;
        assert_eq!(c.validate().unwrap_err().key, "motion.arm_speed_dps");
    }
}

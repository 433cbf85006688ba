//! Instrument profiles (`config/instrument/*.toml`): which controllers a rig
//! has, which axis plays which role, the detector and its dark policy
//! (`docs/hardware.md` §5).
//!
//! Loaded through `config::load`, so a wrong key or value names file, line
//! and key. Checks that need the whole profile (an axis naming a controller
//! that is not there, a Zaber axis without a device number) are made by
//! [`Validate`] too, and [`Profile::check_reach`] refuses a plan whose poses
//! lie outside the axes' limits before anything moves.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::domain::{Interval, OCCLUSION_MIN_DEG, OutOfDomain, Validate};
use crate::sim::rig::Role;
use crate::sweep::plan::Plan;
use crate::units::AxisScale;

/// A whole instrument profile.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    /// The instrument as a whole.
    pub instrument: InstrumentSection,
    /// Controllers by name (one serial port or TCP address each).
    pub controllers: BTreeMap<String, Controller>,
    /// Axes by role.
    #[serde(default)]
    pub axes: Axes,
    /// The detector.
    pub detector: DetectorSection,
}

/// `[instrument]`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct InstrumentSection {
    /// A name for people.
    pub name: String,
    /// Closest the detector arm may come to the source arm, degrees.
    #[serde(default = "default_occlusion")]
    pub occlusion_min_deg: f64,
    /// The detector arm can pass the source arm in the plane (they sit at
    /// different radii, and only a shadow crosses the beam while moving).
    /// Without that or a tilt axis, a sweep keeps to the specular side of the source.
    #[serde(default)]
    pub arms_can_pass: bool,
    /// How long a sweep waits for a vanished port to come back, s.
    #[serde(default = "default_reconnect")]
    pub reconnect_s: f64,
}

fn default_occlusion() -> f64 {
    6.0
}

fn default_reconnect() -> f64 {
    30.0
}

/// The wire protocol a controller speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
pub enum Protocol {
    /// GSP ASCII v1 (GSP-SIM): axes, lamp, shutter, holder and spectrometer in one.
    #[serde(rename = "gsp-ascii")]
    GspAscii,
    /// Zaber ASCII stages.
    #[serde(rename = "zaber-ascii")]
    ZaberAscii,
    /// Newport SMC100 / CONEX-CC.
    #[serde(rename = "newport-smc100")]
    NewportSmc100,
    /// Photo Research PR-655 / PR-670.
    #[serde(rename = "pr655")]
    Pr655,
    /// Ocean Insight OBP spectrometers over serial.
    #[serde(rename = "ocean-obp")]
    OceanObp,
}

impl Protocol {
    /// The protocol's name in a profile.
    pub fn word(self) -> &'static str {
        match self {
            Protocol::GspAscii => "gsp-ascii",
            Protocol::ZaberAscii => "zaber-ascii",
            Protocol::NewportSmc100 => "newport-smc100",
            Protocol::Pr655 => "pr655",
            Protocol::OceanObp => "ocean-obp",
        }
    }

    /// The device's factory baud rate.
    pub fn default_baud(self) -> u32 {
        match self {
            Protocol::GspAscii | Protocol::ZaberAscii | Protocol::OceanObp => 115_200,
            Protocol::NewportSmc100 => 57_600,
            Protocol::Pr655 => 9_600,
        }
    }

    /// True if the protocol moves axes.
    pub fn moves(self) -> bool {
        matches!(self, Protocol::ZaberAscii | Protocol::NewportSmc100)
    }

    /// True if the protocol measures spectra.
    pub fn measures(self) -> bool {
        matches!(self, Protocol::GspAscii | Protocol::Pr655 | Protocol::OceanObp)
    }
}

/// `[controllers.NAME]`: one device (or daisy chain) on one port.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Controller {
    /// Its protocol.
    pub protocol: Protocol,
    /// Serial device path.
    pub port: Option<String>,
    /// `host:port` of a TCP bridge or Ethernet controller.
    pub tcp: Option<String>,
    /// Baud rate (the protocol's factory default if absent).
    pub baud: Option<u32>,
}

impl Controller {
    /// The baud rate to open the port at.
    pub fn baud(&self) -> u32 {
        self.baud.unwrap_or(self.protocol.default_baud())
    }
}

/// `[axes]`: an axis per role.
#[derive(Debug, Clone, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Axes {
    /// The source arm: position = θi.
    pub incidence: Option<Axis>,
    /// The detector arm: position = signed θv.
    pub view: Option<Axis>,
    /// Sample rotation ψ.
    pub rotation: Option<Axis>,
    /// Out-of-plane tilt of the detector arm.
    pub tilt: Option<Axis>,
    /// Sample / white-standard changer.
    pub holder: Option<Axis>,
}

impl Axes {
    /// The axes present, with their roles.
    pub fn iter(&self) -> impl Iterator<Item = (Role, &Axis)> {
        [
            (Role::Incidence, &self.incidence),
            (Role::View, &self.view),
            (Role::Tilt, &self.tilt),
            (Role::Rotation, &self.rotation),
            (Role::Holder, &self.holder),
        ]
        .into_iter()
        .filter_map(|(r, a)| a.as_ref().map(|a| (r, a)))
    }
}

/// `[axes.ROLE]`: where an axis is and how its native units map to degrees (or mm).
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Axis {
    /// The controller it is on.
    pub controller: String,
    /// Zaber device number on the chain.
    pub device: Option<u8>,
    /// Zaber axis on the device.
    pub axis: Option<u8>,
    /// SMC100 controller address.
    pub address: Option<u8>,
    /// Native units per degree (angle axes).
    pub native_per_deg: Option<f64>,
    /// Native units per millimetre (the holder).
    pub native_per_mm: Option<f64>,
    /// Offset added before scaling, degrees (mm for the holder).
    #[serde(default, alias = "offset_mm")]
    pub offset_deg: f64,
    /// The axis counts the other way.
    #[serde(default)]
    pub invert: bool,
    /// Travel allowed, degrees.
    pub limits_deg: Option<[f64; 2]>,
    /// Holder position that puts the sample in the beam, mm.
    pub sample_mm: Option<f64>,
    /// Holder position that puts the white standard in the beam, mm.
    pub white_mm: Option<f64>,
}

impl Axis {
    /// Native units ↔ degrees (or mm).
    pub fn scale(&self) -> AxisScale {
        AxisScale {
            native_per_unit: self.native_per_deg.or(self.native_per_mm).unwrap_or(1.0),
            offset: self.offset_deg,
            invert: self.invert,
        }
    }

    /// The travel allowed, degrees (the whole circle if unset).
    pub fn limits(&self) -> [f64; 2] {
        self.limits_deg.unwrap_or([-180.0, 180.0])
    }
}

/// How darks are taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum DarkPolicy {
    /// The detector subtracts its own dark.
    None,
    /// The detector's shutter closes.
    Shutter,
    /// The lamp goes off (a person is asked to switch it off and on).
    LampOff,
    /// A person is asked to block the beam.
    Prompt,
}

/// `[detector]`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct DetectorSection {
    /// The controller that is the detector.
    pub controller: String,
    /// How darks are taken.
    pub dark: DarkPolicy,
}

const ANGLE_DEG: Interval = Interval::closed(-360.0, 360.0);
const SCALE: Interval = Interval::above(0.0, 1e12);
const HOLDER_MM: Interval = Interval::closed(-10_000.0, 10_000.0);
const RECONNECT_S: Interval = Interval::closed(0.0, 3600.0);

impl Validate for Profile {
    fn validate(&self) -> Result<(), OutOfDomain> {
        OCCLUSION_MIN_DEG.check("instrument.occlusion_min_deg", self.instrument.occlusion_min_deg)?;
        RECONNECT_S.check("instrument.reconnect_s", self.instrument.reconnect_s)?;
        if self.controllers.is_empty() {
            return Err(OutOfDomain::new(
                "controllers",
                "a profile needs at least one controller",
            ));
        }
        for (name, c) in &self.controllers {
            let key = format!("controllers.{name}");
            match (&c.port, &c.tcp) {
                (Some(_), Some(_)) => {
                    return Err(OutOfDomain::new(format!("{key}.tcp"), "give `port` or `tcp`, not both"));
                }
                (None, None) => {
                    return Err(OutOfDomain::new(
                        key,
                        "needs `port = \"/dev/…\"` or `tcp = \"host:port\"`",
                    ));
                }
                _ => {}
            }
            if let Some(b) = c.baud
                && !(300..=4_000_000).contains(&b)
            {
                return Err(OutOfDomain::new(
                    format!("{key}.baud"),
                    format!("{b} is not a baud rate (300–4000000)"),
                ));
            }
        }
        let gsp = self.controllers.values().any(|c| c.protocol == Protocol::GspAscii);
        let mut taken: Vec<(&str, u8, u8, Role)> = Vec::new();
        for (role, axis) in self.axes.iter() {
            self.check_axis(role, axis)?;
            let at = (
                axis.controller.as_str(),
                axis.device.or(axis.address).unwrap_or(1),
                axis.axis.unwrap_or(1),
            );
            if let Some((.., other)) = taken.iter().find(|t| (t.0, t.1, t.2) == at) {
                return Err(OutOfDomain::new(
                    format!("axes.{}.controller", role_word(role)),
                    format!(
                        "the same axis as axes.{}: each role needs an axis of its own",
                        role_word(*other)
                    ),
                ));
            }
            taken.push((at.0, at.1, at.2, role));
        }
        if !gsp {
            for (role, a) in [
                ("incidence", &self.axes.incidence),
                ("view", &self.axes.view),
                ("rotation", &self.axes.rotation),
            ] {
                if a.is_none() {
                    return Err(OutOfDomain::new(format!("axes.{role}"), "a rig needs this axis"));
                }
            }
        }
        let d = &self.detector;
        let Some(c) = self.controllers.get(&d.controller) else {
            return Err(OutOfDomain::new(
                "detector.controller",
                format!("no controller named {:?}", d.controller),
            ));
        };
        if !c.protocol.measures() {
            return Err(OutOfDomain::new(
                "detector.controller",
                format!(
                    "{:?} speaks {}, which takes no spectra",
                    d.controller,
                    c.protocol.word()
                ),
            ));
        }
        let fits = match c.protocol {
            Protocol::Pr655 => d.dark == DarkPolicy::None,
            Protocol::OceanObp => matches!(d.dark, DarkPolicy::LampOff | DarkPolicy::Prompt),
            Protocol::GspAscii => d.dark == DarkPolicy::Shutter,
            _ => false,
        };
        if !fits {
            let why = match c.protocol {
                Protocol::Pr655 => "the PR-655 subtracts its own dark: use \"none\"",
                Protocol::OceanObp => {
                    "an Ocean spectrometer over serial has no shutter and does not subtract its dark: use \"lamp-off\" or \"prompt\""
                }
                _ => "GSP takes its darks with its shutter: use \"shutter\"",
            };
            return Err(OutOfDomain::new("detector.dark", why));
        }
        Ok(())
    }
}

impl Profile {
    fn check_axis(&self, role: Role, a: &Axis) -> Result<(), OutOfDomain> {
        let key = format!("axes.{}", role_word(role));
        let Some(c) = self.controllers.get(&a.controller) else {
            return Err(OutOfDomain::new(
                format!("{key}.controller"),
                format!("no controller named {:?}", a.controller),
            ));
        };
        match c.protocol {
            Protocol::ZaberAscii => {
                if a.address.is_some() {
                    return Err(OutOfDomain::new(
                        format!("{key}.address"),
                        "Zaber axes have `device` and `axis` (`address` is the SMC100's)",
                    ));
                }
                let device = a
                    .device
                    .ok_or_else(|| OutOfDomain::new(format!("{key}.device"), "a Zaber axis needs its device number"))?;
                if !(1..=99).contains(&device) {
                    return Err(OutOfDomain::new(
                        format!("{key}.device"),
                        format!("{device} is not 1–99"),
                    ));
                }
                if a.axis.is_some_and(|x| !(1..=9).contains(&x)) {
                    return Err(OutOfDomain::new(format!("{key}.axis"), "a Zaber axis number is 1–9"));
                }
                if a.address.is_some() {
                    return Err(OutOfDomain::new(
                        format!("{key}.address"),
                        "Zaber axes have `device` and `axis`",
                    ));
                }
            }
            Protocol::NewportSmc100 => {
                let addr = a.address.unwrap_or(1);
                if !(1..=31).contains(&addr) {
                    return Err(OutOfDomain::new(
                        format!("{key}.address"),
                        format!("{addr} is not 1–31"),
                    ));
                }
                if a.device.is_some() || a.axis.is_some() {
                    return Err(OutOfDomain::new(
                        format!("{key}.device"),
                        "an SMC100 axis has `address`",
                    ));
                }
            }
            other => {
                return Err(OutOfDomain::new(
                    format!("{key}.controller"),
                    format!("{:?} speaks {}, which moves no axes", a.controller, other.word()),
                ));
            }
        }
        let (unit_key, other_key) = if role == Role::Holder {
            ("native_per_mm", "native_per_deg")
        } else {
            ("native_per_deg", "native_per_mm")
        };
        let (unit, other) = if role == Role::Holder {
            (a.native_per_mm, a.native_per_deg)
        } else {
            (a.native_per_deg, a.native_per_mm)
        };
        if other.is_some() {
            return Err(OutOfDomain::new(
                format!("{key}.{other_key}"),
                format!("this axis is scaled by `{unit_key}`"),
            ));
        }
        match unit {
            Some(u) => {
                SCALE.check(&format!("{key}.{unit_key}"), u)?;
            }
            None => {
                return Err(OutOfDomain::new(
                    format!("{key}.{unit_key}"),
                    "missing: native units per unit",
                ));
            }
        }
        ANGLE_DEG.check(&format!("{key}.offset_deg"), a.offset_deg)?;
        if let Some([lo, hi]) = a.limits_deg {
            ANGLE_DEG.check(&format!("{key}.limits_deg"), lo)?;
            ANGLE_DEG.check(&format!("{key}.limits_deg"), hi)?;
            if lo >= hi {
                return Err(OutOfDomain::new(
                    format!("{key}.limits_deg"),
                    format!("[{lo}, {hi}] is empty"),
                ));
            }
        }
        if role == Role::Holder {
            for (k, v) in [("sample_mm", a.sample_mm), ("white_mm", a.white_mm)] {
                match v {
                    Some(v) => {
                        HOLDER_MM.check(&format!("{key}.{k}"), v)?;
                    }
                    None => return Err(OutOfDomain::new(format!("{key}.{k}"), "the holder needs this position")),
                }
            }
        } else if a.sample_mm.is_some() || a.white_mm.is_some() {
            return Err(OutOfDomain::new(
                format!("{key}.sample_mm"),
                "only the holder has sample and white positions",
            ));
        }
        Ok(())
    }

    /// What an axis cannot reach of `poses` (`[inc, rcv, tilt, rot]`), in
    /// words: the whole range the poses need against the axis's travel, so
    /// one edit of the limits suffices.
    pub fn check_reach(&self, poses: impl IntoIterator<Item = [f64; 4]>) -> Result<(), String> {
        let axes = [
            (Role::Incidence, &self.axes.incidence, "θi"),
            (Role::View, &self.axes.view, "θv"),
            (Role::Tilt, &self.axes.tilt, "tilt"),
            (Role::Rotation, &self.axes.rotation, "ψ"),
        ];
        let mut range = [[f64::INFINITY, f64::NEG_INFINITY]; 4];
        for pose in poses {
            for (i, r) in range.iter_mut().enumerate() {
                r[0] = r[0].min(pose[i]);
                r[1] = r[1].max(pose[i]);
            }
        }
        for (role, axis, name) in &axes {
            let Some(i) = role.pose_index() else { continue };
            let [need_lo, need_hi] = range[i];
            if need_lo > need_hi {
                continue;
            }
            let needs = if need_lo == need_hi {
                format!("{name} = {need_lo}°")
            } else {
                format!("{name} from {need_lo}° to {need_hi}°")
            };
            match axis {
                Some(a) => {
                    let [lo, hi] = a.limits();
                    if need_lo < lo - 1e-9 || need_hi > hi + 1e-9 {
                        return Err(format!(
                            "the plan needs {needs} but axes.{} reaches only [{lo}, {hi}]°",
                            role_word(*role)
                        ));
                    }
                }
                None if (need_lo.abs() > 1e-9 || need_hi.abs() > 1e-9) && !self.is_gsp() => {
                    return Err(format!(
                        "the plan needs {needs} but the profile has no axes.{} (set geometry so it stays 0)",
                        role_word(*role)
                    ));
                }
                None => {}
            }
        }
        Ok(())
    }

    /// Fits `plan` to the rig: the far side of the source left out when the
    /// arms can neither pass nor go round, straight moves (no tilted detour)
    /// when they can pass, and the first pose beyond an axis's travel refused.
    pub fn fit_plan(&self, plan: &mut Plan) -> Result<PlanFit, String> {
        let mut fit = PlanFit::default();
        if self.near_side_only() {
            fit.far_side_left_out = plan.near_side_only();
        } else if self.passes_source_straight() {
            // The arms pass each other in the plane: no detour is needed, none is possible.
            for s in &mut plan.steps {
                fit.straight += usize::from(!s.via.is_empty());
                s.via.clear();
            }
        }
        let poses = plan
            .steps
            .iter()
            .flat_map(|s| s.via.iter().copied().chain([s.point.pose()]));
        self.check_reach(poses)
            .map_err(|e| format!("the plan does not fit {}: {e}", self.instrument.name))?;
        Ok(fit)
    }

    /// What the detector's spectra are: radiances from a PR-655, counts otherwise.
    pub fn spectrum_unit(&self) -> crate::sweep::event::SpectrumUnit {
        use crate::sweep::event::SpectrumUnit;
        match self.controllers.get(&self.detector.controller).map(|c| c.protocol) {
            Some(Protocol::Pr655) => SpectrumUnit::Radiance,
            _ => SpectrumUnit::Counts,
        }
    }

    /// True if a plan must keep to the specular side of the source: the arms
    /// can neither pass each other nor go round by the tilt axis.
    pub fn near_side_only(&self) -> bool {
        !self.is_gsp() && self.axes.tilt.is_none() && !self.instrument.arms_can_pass
    }

    /// True if the detector arm passes the source arm in the plane: a rig
    /// whose arms may pass (`arms_can_pass`) and that has no tilt axis to go
    /// round by. No move goes round the source.
    pub fn passes_source_straight(&self) -> bool {
        !self.is_gsp() && self.axes.tilt.is_none() && self.instrument.arms_can_pass
    }

    /// True if the instrument is a GSP ASCII one (all axes and the detector on one link).
    pub fn is_gsp(&self) -> bool {
        self.controllers.values().any(|c| c.protocol == Protocol::GspAscii)
    }
}

/// What fitting a plan to a rig changed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PlanFit {
    /// Points on the far side of the source left out.
    pub far_side_left_out: usize,
    /// Moves that pass the source straight instead of round it.
    pub straight: usize,
}

/// A role's key in `[axes]`.
pub fn role_word(role: Role) -> &'static str {
    match role {
        Role::Incidence => "incidence",
        Role::View => "view",
        Role::Tilt => "tilt",
        Role::Rotation => "rotation",
        Role::Holder => "holder",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    /// The example of `docs/hardware.md` §5, verbatim.
    fn example() -> String {
        let doc = include_str!("../../docs/hardware.md");
        let start = doc.find("```toml\n[instrument]").unwrap() + "```toml\n".len();
        let end = start + doc[start..].find("```").unwrap();
        doc[start..end].to_string()
    }

    fn parse(text: &str) -> Result<Profile, String> {
        crate::config::parse::<Profile>(Path::new("rig.toml"), text).map_err(|e| e.to_string())
    }

    #[test]
    fn the_hardware_md_example_loads_as_written() {
        let p = parse(&example()).unwrap();
        assert_eq!(p.instrument.name, "lab goniometer");
        assert_eq!(p.controllers["stages"].protocol, Protocol::ZaberAscii);
        assert_eq!(p.controllers["turntable"].baud(), 57_600);
        let holder = p.axes.holder.as_ref().unwrap();
        assert_eq!((holder.sample_mm, holder.white_mm), (Some(0.0), Some(50.0)));
        assert_eq!(p.axes.view.as_ref().unwrap().scale().to_native(1.0), 12800.0);
        assert_eq!(p.detector.dark, DarkPolicy::None);
        assert!(p.axes.tilt.is_none());
        assert!(p.near_side_only());
    }

    #[test]
    fn errors_name_the_line_and_key() {
        let text = example().replace("axis = 2", "axis = 12");
        let e = parse(&text).unwrap_err();
        let line = text.lines().position(|l| l == "axis = 12").unwrap() + 1;
        assert!(
            e.starts_with(&format!("rig.toml:{line}:1: key `axes.view.axis`")),
            "{e}"
        );

        let text = example().replace("controller = \"turntable\"", "controller = \"turntabel\"");
        let e = parse(&text).unwrap_err();
        assert!(
            e.contains("key `axes.rotation.controller`") && e.contains("turntabel"),
            "{e}"
        );

        let text = example().replace("dark = \"none\"", "dark = \"shutter\"");
        let e = parse(&text).unwrap_err();
        assert!(
            e.contains("key `detector.dark`") && e.contains("subtracts its own dark"),
            "{e}"
        );

        let text = example().replace("native_per_deg = 1.0", "native_per_deg = 0.0");
        assert!(parse(&text).unwrap_err().contains("axes.rotation.native_per_deg"));

        let text = example().replace("white_mm = 50.0\n", "");
        assert!(parse(&text).unwrap_err().contains("axes.holder.white_mm"));

        let text = example().replacen("device = 1\naxis = 2", "device = 1\naxis = 1", 1);
        let e = parse(&text).unwrap_err();
        assert!(
            e.contains("key `axes.view.controller`") && e.contains("the same axis as axes.incidence"),
            "{e}"
        );

        let text = example().replacen("device = 1\naxis = 1", "address = 1", 1);
        let e = parse(&text).unwrap_err();
        assert!(e.contains("`address` is the SMC100's"), "{e}");

        let text = example().replace("protocol = \"pr655\"", "protocol = \"pr-655\"");
        let e = parse(&text).unwrap_err();
        assert!(e.contains("pr-655"), "{e}");
    }

    #[test]
    fn every_shipped_profile_loads() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/instrument");
        let mut n = 0;
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            crate::config::load::<Profile>(&path).unwrap_or_else(|e| panic!("{e}"));
            n += 1;
        }
        assert!(n >= 3);
    }

    #[test]
    fn a_plan_outside_the_axes_is_refused_in_words() {
        let p = parse(&example()).unwrap();
        assert!(p.check_reach([[45.0, -30.0, 0.0, 90.0]]).is_ok());
        let e = p.check_reach([[45.0, -30.0, 0.0, 175.0]]).unwrap_err();
        assert!(e.contains("ψ = 175°") && e.contains("[-170, 170]"), "{e}");
        let e = p
            .check_reach([[45.0, -30.0, 0.0, -175.0], [45.0, -30.0, 0.0, 175.0]])
            .unwrap_err();
        assert!(e.contains("ψ from -175° to 175°"), "{e}");
        let e = p.check_reach([[45.0, -30.0, 20.0, 0.0]]).unwrap_err();
        assert!(e.contains("no axes.tilt"), "{e}");
    }
}

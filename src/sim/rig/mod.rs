//! Simulated lab hardware: the devices a goniometer rig is built from, each
//! speaking its vendor's protocol, sharing one optical [`Bench`].
//!
//! Layer 3, beside GSP-SIM; never imports the drivers (`hw`). A device is a
//! synchronous state machine ([`SimDevice`]) fed the host's bytes and asked
//! for its next wake-up, on a clock in seconds that every device of a rig
//! shares (one origin); [`serve_device`] runs one over a byte stream on the
//! tokio clock, virtual under a paused runtime. Motion devices write their
//! axes' positions into the bench through an [`AxisBinding`]; detectors read
//! the radiance of what is in the beam from it.
//!
//! The physics clock (lamp drift) follows the rig's activity: it is the sum
//! of the time each device spends moving or measuring, whatever the host does
//! between, so retries, time-outs and the order in which a host starts the
//! moves of several ports never change what is measured (GSP-SIM's clock,
//! one device's, stops during its recovery from a fault for the same end).

pub mod obp;
pub mod pr655;
pub mod smc100;
pub mod zaber;

use std::collections::HashMap;
use std::io;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::time::Instant;

use super::SimConfig;
use super::optics::{Optics, planck};
use crate::protocol::command::HolderSlot;
use crate::units::AxisScale;

/// Spectral irradiance on the sample at normal incidence and 560 nm,
/// W·m⁻²·nm⁻¹ (a 100 W halogen lamp about half a metre away).
pub const IRRADIANCE_560: f64 = 0.5;

/// How long before the rig's clock starts the lab switched the lamp on, s
/// (warm: a rig has no lamp controller, so the lamp is on before a session).
pub const LAMP_ON_BEFORE_S: f64 = 1800.0;

/// Which physical axis a controller's axis moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// The source arm: θi.
    Incidence,
    /// The detector arm: signed θv.
    View,
    /// Out-of-plane tilt of the detector arm.
    Tilt,
    /// Sample rotation ψ about its normal.
    Rotation,
    /// The sample/white changer (millimetres).
    Holder,
}

impl Role {
    /// The role's index in a pose `[inc, rcv, tilt, rot]`, if it is an angle.
    pub fn pose_index(self) -> Option<usize> {
        match self {
            Role::Incidence => Some(0),
            Role::View => Some(1),
            Role::Tilt => Some(2),
            Role::Rotation => Some(3),
            Role::Holder => None,
        }
    }
}

/// How a simulated controller's axis drives the bench.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisBinding {
    /// What the axis moves.
    pub role: Role,
    /// Native units ↔ degrees (millimetres for the holder).
    pub scale: AxisScale,
    /// Holder positions (sample, white), mm; unused for angles.
    pub holder_mm: (f64, f64),
}

/// How far from a holder position still counts as in the beam, mm.
const HOLDER_TOLERANCE_MM: f64 = 0.5;

/// The optical bench a rig's simulated devices share: the true pose, what is
/// in the beam, the lamp, the physics clock and the physics noise stream.
pub struct Bench {
    optics: Optics,
    pose: [f64; 4],
    holder: Option<HolderSlot>,
    lamp_on: bool,
    rng: ChaCha8Rng,
    phys: f64,
    /// Since when each busy device has been busy.
    busy_since: HashMap<usize, f64>,
}

/// A bench shared between the devices of one rig.
pub type SharedBench = Arc<Mutex<Bench>>;

impl Bench {
    /// The bench of `cfg` (lamp, detector response, sample and seed as GSP-SIM's), at home, lamp on.
    pub fn new(cfg: &SimConfig) -> Bench {
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        rng.set_stream(0);
        Bench {
            optics: Optics::new(&cfg.lamp, &cfg.detector, &cfg.sample),
            pose: [0.0; 4],
            holder: Some(HolderSlot::Sample),
            lamp_on: true,
            rng,
            phys: 0.0,
            busy_since: HashMap::new(),
        }
    }

    /// This bench behind a lock, for the devices to share.
    pub fn shared(self) -> SharedBench {
        Arc::new(Mutex::new(self))
    }

    /// Device `id` (any number unique within the rig) starts (`busy`) or
    /// ends moving or measuring at `now`; its busy time adds to the physics clock.
    pub fn set_busy(&mut self, now: f64, id: usize, busy: bool) {
        match (busy, self.busy_since.get(&id).copied()) {
            (true, None) => {
                self.busy_since.insert(id, now);
            }
            (false, Some(since)) => {
                self.phys += (now - since).max(0.0);
                self.busy_since.remove(&id);
            }
            _ => {}
        }
    }

    /// Seconds of rig activity so far.
    pub fn physics_time(&self) -> f64 {
        self.phys
    }

    /// Puts an axis at native position `native` through `binding`.
    pub fn set_axis(&mut self, binding: &AxisBinding, native: f64) {
        let value = binding.scale.to_unit(native);
        match binding.role.pose_index() {
            Some(i) => self.pose[i] = value,
            None => {
                let (sample, white) = binding.holder_mm;
                self.holder = if (value - sample).abs() <= HOLDER_TOLERANCE_MM {
                    Some(HolderSlot::Sample)
                } else if (value - white).abs() <= HOLDER_TOLERANCE_MM {
                    Some(HolderSlot::White)
                } else {
                    None
                };
            }
        }
    }

    /// Puts the white standard or the sample in the beam (a person doing it at a prompt).
    pub fn set_holder(&mut self, slot: Option<HolderSlot>) {
        self.holder = slot;
    }

    /// Switches the lamp (a person at a prompt, for a lamp-off dark).
    pub fn set_lamp(&mut self, on: bool) {
        self.lamp_on = on;
    }

    /// The true pose `[inc, rcv, tilt, rot]`, degrees.
    pub fn pose(&self) -> [f64; 4] {
        self.pose
    }

    /// What is in the beam (nothing while the holder is between positions).
    pub fn holder(&self) -> Option<HolderSlot> {
        self.holder
    }

    /// Spectral irradiance on the sample plane at `nm`, W·m⁻²·nm⁻¹, noise-free,
    /// following the lamp's drift on the physics clock.
    pub fn irradiance(&self, nm: f64) -> f64 {
        if !self.lamp_on {
            return 0.0;
        }
        let t = self.optics.lamp().color_temp_k;
        let level = self.optics.lamp_level(self.phys + LAMP_ON_BEFORE_S);
        let cos_i = self.pose[0].to_radians().cos().max(0.0);
        IRRADIANCE_560 * planck(nm, t) / planck(560.0, t) * cos_i * level
    }

    /// Spectral radiance toward the detector at `nm`, W·sr⁻¹·m⁻²·nm⁻¹, noise-free:
    /// β E / π of what is in the beam (nothing between holder positions).
    pub fn radiance(&self, nm: f64) -> f64 {
        self.radiance_at(&[nm])[0]
    }

    /// [`Bench::radiance`] at each of `nms`, the beam's geometry evaluated once.
    pub fn radiance_at(&self, nms: &[f64]) -> Vec<f64> {
        match self.holder {
            Some(slot) => {
                let beam = self.optics.beam(slot, self.pose);
                nms.iter()
                    .map(|&nm| beam.at(nm) * self.irradiance(nm) / std::f64::consts::PI)
                    .collect()
            }
            None => vec![0.0; nms.len()],
        }
    }

    /// The physics noise stream: a detector draws a fixed number of normals per measurement.
    pub fn rng(&mut self) -> &mut ChaCha8Rng {
        &mut self.rng
    }
}

/// Locks a shared bench (a poisoned lock still holds a usable bench).
pub fn lock(bench: &SharedBench) -> MutexGuard<'_, Bench> {
    bench.lock().unwrap_or_else(|p| p.into_inner())
}

/// Fault rates of one simulated device (probability per opportunity); all off by default.
#[derive(Debug, Clone, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct DeviceFaults {
    /// A reply never sent.
    pub lose: f64,
    /// A byte of a reply flipped.
    pub garble: f64,
    /// The device reboots on a command (losing its reference).
    pub reset: f64,
    /// A move stalls or trips a limit partway.
    pub stall: f64,
}

/// Which fault happens at an opportunity.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// Drop the reply.
    Lose,
    /// Flip a byte of the reply.
    Garble,
}

/// Draws a device's faults from its own ChaCha8 stream, so faults never
/// disturb the physics stream.
pub struct FaultDice {
    rates: DeviceFaults,
    rng: ChaCha8Rng,
}

impl FaultDice {
    /// Dice for `rates`, seeded by the rig's seed and the device's number.
    pub fn new(rates: DeviceFaults, seed: u64, device: usize) -> FaultDice {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(100 + device as u64);
        FaultDice { rates, rng }
    }

    /// The wire fault for the next reply, if any (one draw per reply).
    pub fn on_reply(&mut self) -> Option<Fault> {
        let u: f64 = self.rng.random();
        if u < self.rates.lose {
            Some(Fault::Lose)
        } else if u < self.rates.lose + self.rates.garble {
            Some(Fault::Garble)
        } else {
            None
        }
    }

    /// Whether the device reboots on this command (one draw per command).
    pub fn on_command(&mut self) -> bool {
        self.rng.random::<f64>() < self.rates.reset
    }

    /// Where along an accepted move it stalls (a fraction), if it does.
    pub fn on_move(&mut self) -> Option<f64> {
        let (u, f): (f64, f64) = (self.rng.random(), self.rng.random());
        (u < self.rates.stall).then_some(0.1 + 0.8 * f)
    }

    /// Flips one bit of one byte of `bytes`, keeping terminators intact.
    pub fn garble(&mut self, bytes: &mut [u8]) {
        let body: Vec<usize> = (0..bytes.len())
            .filter(|&i| !matches!(bytes[i], b'\r' | b'\n'))
            .collect();
        if body.is_empty() {
            return;
        }
        let i = body[self.rng.random_range(0..body.len())];
        bytes[i] ^= 1 << self.rng.random_range(0..7);
    }
}

/// A simulated device: a synchronous state machine on the rig's clock (seconds).
pub trait SimDevice: Send {
    /// Bytes from the host, arriving at `now`.
    fn receive(&mut self, now: f64, bytes: &[u8]);
    /// Processes every internal event due by `now`.
    fn advance(&mut self, now: f64);
    /// Earliest time something happens on its own (an event or a pending write).
    fn next_wake(&self) -> Option<f64>;
    /// Bytes due for writing by `now`, in order.
    fn take_due(&mut self, now: f64) -> Vec<Vec<u8>>;
}

async fn sleep_until_wake(origin: Instant, wake: Option<f64>) {
    match wake {
        Some(t) => tokio::time::sleep_until(origin + Duration::from_micros((t.max(0.0) * 1e6).round() as u64)).await,
        None => std::future::pending().await,
    }
}

/// Serves `device` over `io` until the host closes the stream; `origin` is
/// the instant the rig's clock reads zero (the same for every device of a rig).
pub async fn serve_device<D, S>(device: &mut D, origin: Instant, mut io: S) -> io::Result<()>
where
    D: SimDevice + ?Sized,
    S: AsyncRead + AsyncWrite + Unpin,
{
    let mut buf = [0u8; 4096];
    let mut now = origin.elapsed().as_secs_f64();
    loop {
        for chunk in device.take_due(now) {
            io.write_all(&chunk).await?;
        }
        io.flush().await?;
        let wake = device.next_wake();
        tokio::select! {
            biased;
            n = io.read(&mut buf) => {
                now = now.max(origin.elapsed().as_secs_f64());
                match n? {
                    0 => return Ok(()),
                    n => {
                        device.advance(now);
                        device.receive(now, &buf[..n]);
                    }
                }
            }
            () = sleep_until_wake(origin, wake) => {
                now = now.max(origin.elapsed().as_secs_f64()).max(wake.unwrap_or(now));
                device.advance(now);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn white_radiance_is_beta_e_over_pi_and_nothing_between_holder_positions() {
        let mut b = Bench::new(&SimConfig::default());
        let holder = AxisBinding {
            role: Role::Holder,
            scale: AxisScale::new(20997.0),
            holder_mm: (0.0, 50.0),
        };
        b.set_axis(&holder, 50.0 * 20997.0);
        assert_eq!(b.holder(), Some(HolderSlot::White));
        let l = b.radiance(560.0);
        // PTFE β ≈ 0.99 at 0°/45°-ish: about E/π.
        assert!((l / (IRRADIANCE_560 / std::f64::consts::PI) - 1.0).abs() < 0.1, "{l}");
        b.set_axis(&holder, 25.0 * 20997.0);
        assert_eq!(b.radiance(560.0), 0.0);
    }

    #[test]
    fn the_physics_clock_is_the_sum_of_every_devices_busy_time() {
        let mut b = Bench::new(&SimConfig::default());
        b.set_busy(1.0, 7, true);
        b.set_busy(1.5, 8, true);
        // Idle gaps count for nothing; overlapping work counts once per device.
        b.set_busy(3.0, 7, false);
        b.set_busy(3.5, 8, false);
        assert_eq!(b.physics_time(), 4.0);
        b.set_busy(9.0, 7, true);
        b.set_busy(9.0, 7, true);
        b.set_busy(10.0, 7, false);
        b.set_busy(11.0, 7, false);
        assert_eq!(b.physics_time(), 5.0);
    }

    #[test]
    fn a_binding_converts_native_units_into_the_pose() {
        let mut b = Bench::new(&SimConfig::default());
        let view = AxisBinding {
            role: Role::View,
            scale: AxisScale {
                native_per_unit: 12800.0,
                offset: 2.0,
                invert: true,
            },
            holder_mm: (0.0, 0.0),
        };
        b.set_axis(&view, view.scale.to_native(30.0));
        assert!((b.pose()[1] - 30.0).abs() < 1e-12);
    }
}

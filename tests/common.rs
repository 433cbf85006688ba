//! Helpers shared by the integration tests.

use std::time::Duration;

use gonio::driver::{Driver, DriverError};
use gonio::protocol::command::{HolderSlot, Pose, Scan};
use gonio::sim::SimConfig;
use gonio::sim::config::{FaultConfig, FaultKind, ScheduledFault};
use gonio::transport::Transport;

/// `[nm, value]` points interpolated linearly at `nm`, the ends held beyond the
/// table, as the simulator reads its spectra.
pub fn interpolate(table: &[[f64; 2]], nm: f64) -> f64 {
    let i = table.partition_point(|p| p[0] < nm).clamp(1, table.len() - 1);
    let (a, b) = (table[i - 1], table[i]);
    a[1] + (b[1] - a[1]) * ((nm - a[0]) / (b[0] - a[0])).clamp(0.0, 1.0)
}

/// A driver on a fresh in-process simulator.
pub fn simulated(cfg: SimConfig) -> Driver<tokio::io::DuplexStream> {
    let (host, _task) = gonio::sim::spawn_in_memory(cfg);
    Driver::new(host)
}

/// Homes, homing again for as long as the instrument resets under it.
pub async fn home<T: Transport>(d: &mut Driver<T>) -> Result<(), DriverError> {
    loop {
        match d.home().await {
            Err(DriverError::DeviceReset { .. }) => continue,
            other => return other,
        }
    }
}

/// Lamp on and warm, exposure set, homed.
pub async fn prepare<T: Transport>(d: &mut Driver<T>) -> Result<(), DriverError> {
    home(d).await?;
    d.lamp(true).await?;
    d.wait_lamp_ready(Duration::from_secs(3600)).await?;
    d.set_exposure(100, 1, 0).await
}

/// The poses of a scripted sequence: incidences × signed views, skipping occluded ones.
pub fn poses(n: usize) -> Vec<Pose> {
    let mut out = Vec::new();
    let incs = [15.0, 30.0, 45.0, 60.0, 75.0];
    'outer: for rot in [0.0, 45.0, 90.0] {
        for inc in incs {
            // One side of the source only, so no move has to pass it.
            for k in 0..12 {
                let rcv = -inc + 10.0 + 6.0 * f64::from(k);
                if rcv > 85.0 {
                    break;
                }
                out.push(Pose {
                    inc,
                    rcv,
                    tilt: 0.0,
                    rot,
                });
                if out.len() == n {
                    break 'outer;
                }
            }
        }
    }
    out
}

/// Moves to each pose and scans; re-homes and repeats a step after a reset.
pub async fn measure_all<T: Transport>(d: &mut Driver<T>, poses: &[Pose]) -> (Vec<Scan>, u32) {
    let mut scans = Vec::new();
    let mut resets = 0;
    for (i, pose) in poses.iter().enumerate() {
        let nominal = Duration::from_millis(110);
        loop {
            let step = async {
                if i == 0 {
                    d.holder(HolderSlot::Sample).await?;
                }
                d.move_to(*pose).await?;
                d.scan(nominal).await
            };
            match step.await {
                Ok(scan) => {
                    scans.push(scan);
                    break;
                }
                Err(DriverError::DeviceReset { .. }) => {
                    resets += 1;
                    home(d).await.expect("re-home after reset");
                }
                Err(e) => panic!("step {i} at {pose:?}: {e}"),
            }
        }
    }
    (scans, resets)
}

/// A default simulator with one fault at a fixed place.
pub fn scheduled(at: u64, fault: FaultKind) -> SimConfig {
    SimConfig {
        faults: FaultConfig {
            schedule: vec![ScheduledFault { at, fault }],
            ..FaultConfig::default()
        },
        ..SimConfig::default()
    }
}

/// `gonio sim --tcp` on a free loopback port with `args` added; the child and its address.
pub fn sim_on_tcp(args: &[&std::ffi::OsStr]) -> (std::process::Child, String) {
    let mut sim = std::process::Command::new(env!("CARGO_BIN_EXE_gonio"))
        .args(["sim", "--tcp", "127.0.0.1:0"])
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut addr = String::new();
    std::io::BufRead::read_line(&mut std::io::BufReader::new(sim.stdout.take().unwrap()), &mut addr).unwrap();
    (sim, addr.trim().to_string())
}

/// Replays `session` into `out` with the `gonio` binary and requires it to reproduce.
pub fn assert_replays(session: &std::path::Path, out: &std::path::Path) {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_gonio"))
        .arg("replay")
        .arg(session)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "the replay of {} did not reproduce: {}{}",
        session.display(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// An adaptive sweep on the built-in simulator into `out`: `silk-ward` fitted
/// each round (fast), `max_points` in batches of `batch`, with `args` added.
pub fn adaptive_session(out: &std::path::Path, max_points: usize, batch: usize, args: &[&str]) {
    let plan = out.with_extension("plan.toml");
    std::fs::write(
        &plan,
        format!("[adaptive]\nenabled = true\nmodels = [\"silk-ward\"]\nmax_points = {max_points}\nbatch = {batch}\nrestarts = 2\n"),
    )
    .unwrap();
    let done = std::process::Command::new(env!("CARGO_BIN_EXE_gonio"))
        .arg("sweep")
        .args(args)
        .arg("--config")
        .arg(&plan)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(done.status.success(), "{}", String::from_utf8_lossy(&done.stderr));
}

//! Golden transcripts in `protocol/transcripts/`: each is replayed against the
//! simulator (its `>` lines in, its `<` bytes expected out) and against the
//! driver (the scripted mock plays the device), so a codec bug shared by both
//! sides cannot hide. `GONIO_BLESS=1 cargo test golden` rewrites them from a
//! live driver ↔ simulator run; review the diff before committing it.

use std::path::{Path, PathBuf};
use std::time::Duration;

use gonio::driver::{Driver, DriverError};
use gonio::protocol::command::{GONIO, Home, Pose, SPECTRO};
use gonio::protocol::transcript::{Direction, Transcript};
use gonio::sim::SimConfig;
use gonio::transport::BoxedTransport;
use gonio::transport::mock::Script;
use gonio::transport::tap::{MemoryRecorder, Tap};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::time::Instant;

/// (file name, what it shows, simulator settings)
const SCENARIOS: &[(&str, &str, &str)] = &[
    ("boot_and_homing", "Identify both devices, home, read back.", ""),
    (
        "measured_point",
        "Lamp on and warm, exposure, a geometry move, a scan and its fetch.",
        "[lamp]\nwarmup_s = 8.0",
    ),
    ("reject_badcommand", "An unknown setting name is BADCOMMAND.", ""),
    ("reject_baddata", "An integration time of 0 ms is BADDATA.", ""),
    ("reject_badaxis", "There is no axis 5.", ""),
    (
        "reject_badcrc",
        "A command damaged on the way in is answered BADCRC and sent again.",
        "[faults]\nschedule = [{ at = 1, fault = \"garble_in\" }]",
    ),
    ("reject_again", "Fetching before any scan is AGAIN.", ""),
    ("reject_noref", "Moving before homing is NOREF.", ""),
    ("reject_limit", "An incidence of 90° is outside the travel: LIMIT.", ""),
    (
        "reject_occluded",
        "θi = 0°, θv = 0° puts the detector on the source: OCCLUDED.",
        "",
    ),
    (
        "reject_lampoff",
        "A scan with the lamp off and the shutter open is LAMPOFF.",
        "",
    ),
    ("reject_statusbusy", "Homing while homing is STATUSBUSY.", ""),
    (
        "reject_fault",
        "After a lamp failure, `lamp on` is FAULT until `lamp off`.",
        "[lamp]\nwarmup_s = 0.0\n[faults]\nschedule = [{ at = 1, fault = \"lamp\" }]",
    ),
    (
        "fault_timeout",
        "The first reply is never sent: the host repeats the command (same id).",
        "[faults]\nschedule = [{ at = 1, fault = \"timeout\" }]",
    ),
    (
        "fault_garble",
        "A digit of the first reply is flipped: the checksum fails, the host asks again.",
        "[faults]\nschedule = [{ at = 1, fault = \"garble\" }]",
    ),
    (
        "fault_split",
        "The first reply arrives in two pieces and is reassembled.",
        "[faults]\nschedule = [{ at = 1, fault = \"split\" }]",
    ),
    (
        "fault_truncate",
        "The first reply is cut short; the host resynchronises on the next `@`.",
        "[faults]\nschedule = [{ at = 1, fault = \"truncate\" }]",
    ),
    (
        "fault_duplicate",
        "The first reply comes twice; the copy is dropped by id.",
        "[faults]\nschedule = [{ at = 1, fault = \"duplicate\" }]",
    ),
    (
        "fault_late",
        "The first reply comes after the host's time-out; the repeat is answered and the late copy dropped.",
        "[faults]\nschedule = [{ at = 1, fault = \"late\" }]",
    ),
    (
        "fault_reset",
        "The goniometer reboots on the first command after homing: banner, RESET alert, re-home.",
        "[faults]\nschedule = [{ at = 6, fault = \"reset\" }]",
    ),
    (
        "fault_limit",
        "A move stops on a limit switch: WL alert, error word.",
        "[faults]\nschedule = [{ at = 1, fault = \"limit\" }]",
    ),
    (
        "fault_lamp",
        "The lamp fails at a scan: FL, counts fall to dark.",
        "[lamp]\nwarmup_s = 0.0\n[faults]\nschedule = [{ at = 1, fault = \"lamp\" }]",
    ),
    (
        "fault_saturation",
        "A scan saturates: WS and five clipped channels.",
        "[lamp]\nwarmup_s = 0.0\n[faults]\nschedule = [{ at = 1, fault = \"saturation\" }]",
    ),
];

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("protocol/transcripts")
}

fn outcome(r: Result<String, DriverError>) -> String {
    match r {
        Ok(s) => format!("ok: {s}"),
        Err(e) => format!("error: {e}"),
    }
}

const SCAN: Duration = Duration::from_millis(110);

async fn scenario(name: &str, d: &mut Driver<BoxedTransport>) -> Result<String, DriverError> {
    match name {
        "boot_and_homing" => {
            let a = d.identify(GONIO).await?;
            let b = d.identify(SPECTRO).await?;
            let before = d.status(0).await?;
            d.home().await?;
            let p = d.positions().await?;
            Ok(format!(
                "{} {}, {before:?} then {:?} at {p:?}",
                a.model,
                b.serial,
                d.status(0).await?
            ))
        }
        "measured_point" => {
            d.home().await?;
            d.lamp(true).await?;
            d.wait_lamp_ready(Duration::from_secs(60)).await?;
            d.set_exposure(100, 1, 0).await?;
            d.move_to(Pose {
                inc: 45.0,
                rcv: -30.0,
                tilt: 0.0,
                rot: 90.0,
            })
            .await?;
            let s = d.scan(SCAN).await?;
            Ok(format!(
                "scan {} of {} channels, peak {}",
                s.scan_id,
                s.counts.len(),
                s.counts.iter().max().unwrap_or(&0)
            ))
        }
        "reject_badcommand" => d.get(GONIO, 0, "colour").await,
        "reject_baddata" => d.set(SPECTRO, 0, "int", 0).await.map(|()| String::new()),
        "reject_badaxis" => d.move_axis(5, 10.0).await.map(|()| String::new()),
        "fault_late" => {
            let id = d.identify(GONIO).await?;
            // Idle long enough for the late copy to arrive; the next command's flush drops it.
            tokio::time::sleep(Duration::from_secs(1)).await;
            let t = d.temperature().await?;
            Ok(format!(
                "{} after {} retries, {t} °C, {} stale line dropped",
                id.model,
                d.stats().retries,
                d.stats().stale
            ))
        }
        "reject_badcrc" | "fault_timeout" | "fault_garble" | "fault_split" | "fault_truncate" => {
            let id = d.identify(GONIO).await?;
            Ok(format!("{} after {} retries", id.model, d.stats().retries))
        }
        "fault_duplicate" => {
            d.identify(GONIO).await?;
            let t = d.temperature().await?;
            Ok(format!("{t} °C, {} stale line dropped", d.stats().stale))
        }
        "reject_again" => d.fetch_scan().await.map(|s| s.scan_id.to_string()),
        "reject_noref" => d
            .move_to(Pose {
                inc: 30.0,
                rcv: 10.0,
                tilt: 0.0,
                rot: 0.0,
            })
            .await
            .map(|()| String::new()),
        "reject_limit" => {
            d.home().await?;
            d.move_axis(1, 90.0).await.map(|()| String::new())
        }
        "reject_occluded" => {
            d.home().await?;
            d.move_to(Pose::default()).await.map(|()| String::new())
        }
        "reject_lampoff" => d.start_scan().await.map(|id| id.to_string()),
        "reject_statusbusy" => {
            d.execute(&Home).await?;
            d.execute(&Home).await.map(|_| String::new())
        }
        "reject_fault" => {
            d.lamp(true).await?;
            let _ = d.scan(SCAN).await;
            d.lamp(true).await.map(|()| String::new())
        }
        "fault_reset" => {
            d.home().await?;
            let first = d.positions().await;
            let reset = matches!(first, Err(DriverError::DeviceReset { .. }));
            d.home().await?;
            Ok(format!("reset seen: {reset}; re-homed at {:?}", d.positions().await?))
        }
        "fault_limit" => {
            d.home().await?;
            let r = d.move_axis(2, 80.0).await;
            let e = d.error_word(2).await?;
            Ok(format!(
                "{}; error word {:?}",
                outcome(r.map(|()| String::new())),
                e.names()
            ))
        }
        "fault_lamp" => {
            d.lamp(true).await?;
            d.scan(SCAN).await.map(|s| format!("{:?}", s.counts))
        }
        "fault_saturation" => {
            d.lamp(true).await?;
            let s = d.scan(SCAN).await?;
            Ok(format!("{} saturated, flag {:?}", s.saturated, s.warning))
        }
        other => panic!("no scenario {other}"),
    }
}

fn sim_config(t: &Transcript) -> SimConfig {
    toml::from_str(&t.settings_toml()).expect("transcript settings")
}

async fn record(name: &str, about: &str, settings: &str) -> String {
    let cfg: SimConfig = toml::from_str(settings).unwrap();
    let (host, _task) = gonio::sim::spawn_in_memory(cfg);
    let rec = MemoryRecorder::new();
    let mut d: Driver<BoxedTransport> = Driver::new(Box::new(Tap::new(host, rec.clone())));
    let result = outcome(scenario(name, &mut d).await);
    let mut comments = vec![format!("GSP ASCII v1 golden transcript: {name}"), about.to_string()];
    comments.push(format!("outcome: {result}"));
    Transcript {
        comments,
        settings: settings.lines().filter(|l| !l.is_empty()).map(str::to_string).collect(),
        entries: rec.entries(),
    }
    .render()
}

/// Feeds the host's lines to a fresh simulator at their recorded times and
/// checks it sends exactly the recorded bytes.
async fn replay_against_simulator(name: &str, t: &Transcript) {
    let (mut host, _task) = gonio::sim::spawn_in_memory(sim_config(t));
    let start = Instant::now();
    let mut i = 0;
    while i < t.entries.len() {
        let e = &t.entries[i];
        match e.dir {
            Direction::ToDevice => {
                tokio::time::sleep_until(start + Duration::from_micros((e.t * 1e6).round() as u64)).await;
                host.write_all(&e.bytes).await.unwrap();
                i += 1;
            }
            Direction::ToHost => {
                let mut want = Vec::new();
                while i < t.entries.len() && t.entries[i].dir == Direction::ToHost {
                    want.extend(&t.entries[i].bytes);
                    i += 1;
                }
                let mut got = vec![0u8; want.len()];
                let r = tokio::time::timeout(Duration::from_secs(30), host.read_exact(&mut got)).await;
                assert!(
                    r.is_ok(),
                    "{name}: simulator fell silent before entry {i}; expected {:?}",
                    String::from_utf8_lossy(&want)
                );
                assert_eq!(
                    String::from_utf8_lossy(&got),
                    String::from_utf8_lossy(&want),
                    "{name}: simulator output differs before entry {i}"
                );
            }
        }
    }
}

/// Plays the device side to the driver and checks it says exactly the recorded lines.
async fn replay_against_driver(name: &str, t: &Transcript) {
    let (mock, handle) = Script::from_transcript(t).build();
    let mut d: Driver<BoxedTransport> = Driver::new(Box::new(mock));
    let got = outcome(scenario(name, &mut d).await);
    let want = t.comments.iter().find_map(|c| c.strip_prefix("outcome: ")).unwrap();
    assert_eq!(got, want, "{name}: the driver's outcome differs");
    handle.finish().unwrap_or_else(|e| panic!("{name}: {e}"));
}

#[tokio::test(start_paused = true)]
async fn golden_transcripts_replay_against_the_simulator_and_the_driver() {
    let bless = std::env::var_os("GONIO_BLESS").is_some();
    for (name, about, settings) in SCENARIOS {
        let path = dir().join(format!("{name}.txt"));
        if bless {
            std::fs::create_dir_all(dir()).unwrap();
            std::fs::write(&path, record(name, about, settings).await).unwrap();
        }
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let t = Transcript::parse(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        replay_against_simulator(name, &t).await;
        replay_against_driver(name, &t).await;
    }
}

#[test]
fn every_transcript_file_has_a_scenario() {
    for entry in std::fs::read_dir(dir()).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        let stem = name.strip_suffix(".txt").unwrap_or(&name);
        assert!(
            SCENARIOS.iter().any(|(n, _, _)| *n == stem),
            "{name} is not replayed by any test"
        );
    }
}

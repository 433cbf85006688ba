//! Unit tests of the simulator core, driven line by line on its own clock.

use super::*;
use crate::protocol::DeviceMessage;

/// The default settings on an ideal link (every byte at once): these tests are of the
/// protocol's semantics, each reply read at the instant of its command.
fn ideal() -> SimConfig {
    SimConfig {
        link: config::LinkConfig { baud: 0 },
        ..SimConfig::default()
    }
}

fn lines(sim: &mut Simulator, now: f64) -> Vec<DeviceMessage> {
    sim.take_due(now)
        .into_iter()
        .flat_map(|b| {
            String::from_utf8(b)
                .unwrap()
                .lines()
                .map(|l| DeviceMessage::decode(l).unwrap())
                .collect::<Vec<_>>()
        })
        .collect()
}

fn send(sim: &mut Simulator, now: f64, cmd: &str) -> Vec<DeviceMessage> {
    sim.receive(now, Request::decode(cmd).unwrap().encode().trim_end());
    lines(sim, now)
}

fn reply(m: &[DeviceMessage]) -> &Reply {
    m.iter()
        .find_map(|l| match l {
            DeviceMessage::Reply(r) => Some(r),
            _ => None,
        })
        .unwrap()
}

fn run_until_idle(sim: &mut Simulator, mut now: f64) -> (f64, Vec<DeviceMessage>) {
    let mut out = Vec::new();
    while let Some(t) = sim.next_wake() {
        now = t.max(now);
        sim.advance(now);
        out.extend(lines(sim, now));
    }
    (now, out)
}

#[test]
fn identity_answers_with_model_version_and_serial() {
    let mut sim = Simulator::new(ideal());
    let r = send(&mut sim, 0.0, "/01 0 01 get id");
    let r = reply(&r);
    assert_eq!(
        (r.accepted, r.id, r.data.as_str()),
        (true, Some(1), "GSP-SIM 1.0.0 SN0001")
    );
    assert_eq!(r.warning, Some(Warning::WH));
}

#[test]
fn homing_ends_with_an_alert_and_clears_not_homed() {
    let mut sim = Simulator::new(ideal());
    let r = send(&mut sim, 0.0, "/01 0 01 home");
    assert!(reply(&r).busy);
    let (t, out) = run_until_idle(&mut sim, 0.0);
    assert!(t > 1.0, "homing takes time: {t}");
    assert!(matches!(&out[..], [DeviceMessage::Alert(a)] if a.warning.is_none() && a.data == "01"));
    let r = send(&mut sim, t, "/01 0 02 get status");
    assert_eq!(reply(&r).data, "READY");
}

#[test]
fn every_rejection_reason_is_reachable() {
    let mut sim = Simulator::new(ideal());
    let why = |m: Vec<DeviceMessage>| reply(&m).rejection();
    assert_eq!(why(send(&mut sim, 0.0, "/01 0 01 jump")), Some(Rejection::BadCommand));
    assert_eq!(
        why(send(&mut sim, 0.0, "/01 1 02 move abs x")),
        Some(Rejection::BadData)
    );
    assert_eq!(why(send(&mut sim, 0.0, "/01 7 03 get pos")), Some(Rejection::BadAxis));
    assert_eq!(
        why(send(&mut sim, 0.0, "/01 1 04 move abs 1000")),
        Some(Rejection::NoRef)
    );
    assert_eq!(why(send(&mut sim, 0.0, "/02 0 05 scan")), Some(Rejection::LampOff));
    assert_eq!(why(send(&mut sim, 0.0, "/02 0 06 get scan")), Some(Rejection::Again));
    send(&mut sim, 0.0, "/01 0 07 home");
    assert_eq!(why(send(&mut sim, 0.1, "/01 0 08 home")), Some(Rejection::StatusBusy));
    let (t, _) = run_until_idle(&mut sim, 0.1);
    assert_eq!(
        why(send(&mut sim, t, "/01 1 09 move abs 90000")),
        Some(Rejection::Limit)
    );
    assert_eq!(
        why(send(&mut sim, t, "/01 0 10 move geom 0 0 0 0")),
        Some(Rejection::Occluded)
    );
    sim.receive(t, "/01 0 11 get id:00");
    assert_eq!(reply(&lines(&mut sim, t)).rejection(), Some(Rejection::BadCrc));
    send(&mut sim, t, "/02 0 12 lamp on");
    sim.lamp = Lamp::Fault;
    assert_eq!(why(send(&mut sim, t, "/02 0 13 lamp on")), Some(Rejection::Fault));
}

#[test]
fn a_repeated_message_id_is_answered_again_without_acting_again() {
    let mut sim = Simulator::new(ideal());
    let first = send(&mut sim, 0.0, "/01 0 01 home");
    let again = send(&mut sim, 0.5, "/01 0 01 home");
    assert_eq!(first, again, "same reply, not STATUSBUSY");
    let (_, out) = run_until_idle(&mut sim, 0.5);
    assert_eq!(out.len(), 1, "one homing, one alert");
}

#[test]
fn scan_takes_integration_time_and_fetches_41_channels() {
    let mut cfg = ideal();
    cfg.lamp.warmup_s = 0.0;
    let mut sim = Simulator::new(cfg);
    send(&mut sim, 0.0, "/02 0 01 lamp on");
    send(&mut sim, 0.0, "/02 0 02 set int 200");
    send(&mut sim, 0.0, "/02 0 03 set avg 2");
    send(&mut sim, 0.0, "/02 0 04 scan");
    let (t, out) = run_until_idle(&mut sim, 0.0);
    assert!((t - 0.42).abs() < 1e-9, "2 × (200 + 10) ms: {t}");
    assert!(matches!(&out[..], [DeviceMessage::Alert(a)] if a.data == "04"));
    let got = send(&mut sim, t, "/02 0 05 get scan");
    assert_eq!(got.len(), 7, "meta, five data lines, reply");
    assert_eq!(reply(&got).data, "41");
    for l in &got {
        assert!(l.encode().len() <= crate::protocol::MAX_LINE, "{}", l.encode());
    }
}

/// A simulator that drops its `at`-th outgoing message.
fn dropping(at: u64) -> SimConfig {
    SimConfig {
        faults: config::FaultConfig {
            schedule: vec![config::ScheduledFault {
                at,
                fault: FaultKind::Timeout,
            }],
            ..Default::default()
        },
        link: config::LinkConfig { baud: 0 },
        ..SimConfig::default()
    }
}

#[test]
fn physics_clock_stops_while_recovering_from_a_dropped_reply() {
    let mut sim = Simulator::new(dropping(1));
    assert!(send(&mut sim, 0.0, "/02 0 01 lamp on").is_empty(), "reply dropped");
    // The host waits a second, then repeats: that second is not instrument time.
    assert!(!send(&mut sim, 1.0, "/02 0 01 lamp on").is_empty());
    send(&mut sim, 1.0, "/02 0 02 get lamp");
    assert_eq!(sim.physics_time(), 0.0);
    send(&mut sim, 3.0, "/02 0 03 get lamp");
    assert_eq!(sim.physics_time(), 2.0);
}

#[test]
fn physics_clock_stops_while_the_host_awaits_a_lost_completion_alert() {
    let mut sim = Simulator::new(dropping(3));
    send(&mut sim, 0.0, "/02 0 01 shutter close");
    send(&mut sim, 0.0, "/02 0 02 scan");
    let (end, alerts) = run_until_idle(&mut sim, 0.0);
    assert!(alerts.is_empty(), "the scan's alert (third message) is dropped");
    let scanned = sim.physics_time();
    assert!((scanned - end).abs() < 1e-9);
    // A host that only reads positions may still be waiting for the alert...
    send(&mut sim, 1.0, "/01 0 03 get pos");
    send(&mut sim, 2.0, "/02 0 04 get status");
    assert_eq!(sim.physics_time(), scanned);
    // ...asking the status is where it moves on, and instrument time runs again.
    send(&mut sim, 3.0, "/02 0 05 get temp");
    assert!((sim.physics_time() - scanned - 1.0).abs() < 1e-9);
}

#[test]
fn help_keeps_every_line_within_80_bytes_with_and_without_a_message_id() {
    let mut sim = Simulator::new(ideal());
    let mut topics = 0;
    for device in ["01", "02", "00"] {
        for id in ["", " 00", " 07", " 42", " 99"] {
            let line = Request::decode(&format!("/{device} 0{id} help")).unwrap().encode();
            sim.receive(0.0, line.trim_end());
            for chunk in sim.take_due(0.0) {
                for line in chunk.split_inclusive(|b| *b == b'\n') {
                    assert!(
                        line.len() <= crate::protocol::MAX_LINE,
                        "{}",
                        String::from_utf8_lossy(line)
                    );
                    topics += usize::from(line.starts_with(b"#"));
                }
            }
        }
    }
    assert_eq!(
        topics,
        5 * (2 * (5 + 4)),
        "every topic of both devices, answered every time"
    );
}

#[test]
fn replies_cross_the_link_at_its_baud_rate() {
    let mut sim = Simulator::new(SimConfig {
        link: config::LinkConfig { baud: 38_400 },
        ..SimConfig::default()
    });
    let cmd = Request::decode("/01 0 07 get id").unwrap().encode();
    let cmd = cmd.trim_end();
    sim.receive(0.0, cmd);
    assert!(lines(&mut sim, 0.0).is_empty(), "nothing has crossed the link yet");
    let due = sim.next_wake().unwrap();
    let out = sim.take_due(due);
    let bytes: usize = out.iter().map(Vec::len).sum();
    // The command's bytes and its line end, then the reply's, ten bit times each at 38 400 baud.
    let want = (cmd.len() + 1 + bytes) as f64 * 10.0 / 38_400.0;
    assert!((due - want).abs() < 1e-9, "{due} vs {want}");
    // Two replies queue behind each other on the one transmitter.
    sim.receive(due, cmd);
    sim.receive(due, cmd);
    let first = sim.next_wake().unwrap();
    sim.take_due(first);
    let second = sim.next_wake().unwrap();
    assert!(
        (second - first - bytes as f64 * 10.0 / 38_400.0).abs() < 1e-9,
        "{first} {second}"
    );
}

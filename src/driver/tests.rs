//! Scripted-mock tests of the driver: each declares the exact conversation.

use super::*;
use crate::protocol::DeviceMessage;
use crate::protocol::command::{GONIO, HolderSlot};
use crate::transport::mock::Script;

fn cmd(device: u8, axis: u8, id: u8, words: &str) -> String {
    Request::new(device, axis, Some(id), words).encode()
}

fn reply(device: u8, axis: u8, id: u8, ok: bool, busy: bool, w: Option<Warning>, data: &str) -> String {
    DeviceMessage::Reply(Reply {
        device,
        axis,
        id: Some(id),
        accepted: ok,
        busy,
        warning: w,
        data: data.into(),
    })
    .encode()
}

fn alert(device: u8, axis: u8, w: Option<Warning>, data: &str) -> String {
    DeviceMessage::Alert(Alert {
        device,
        axis,
        busy: false,
        warning: w,
        data: data.into(),
    })
    .encode()
}

#[tokio::test(start_paused = true)]
async fn identify_sends_an_id_and_a_checksum() {
    let (t, h) = Script::new()
        .expect(cmd(1, 0, 1, "get id"))
        .send(reply(1, 0, 1, true, false, Some(Warning::WH), "GSP-SIM 1.0.0 SN0001"))
        .build();
    let mut d = Driver::new(t);
    let id = d.identify(1).await.unwrap();
    assert_eq!(id.model, "GSP-SIM");
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn a_reply_timeout_is_retried_with_the_same_id_then_reported() {
    let mut s = Script::new();
    for _ in 0..9 {
        s = s.expect(cmd(1, 0, 1, "get pos"));
    }
    let (t, h) = s.build();
    let mut d = Driver::new(t);
    let start = Instant::now();
    let e = d.positions().await.unwrap_err();
    assert!(matches!(e, DriverError::Timeout { attempts: 9, .. }), "{e}");
    assert_eq!(start.elapsed(), Duration::from_secs(9));
    assert!(e.to_string().contains("get pos"));
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn a_garbled_reply_is_never_acted_on_and_the_command_is_asked_again() {
    let good = reply(1, 0, 1, true, false, None, "45000 30000 0 0");
    let mut bad = good.clone().into_bytes();
    bad[15] ^= 1; // a digit of the data
    let (t, h) = Script::new()
        .expect(cmd(1, 0, 1, "get pos"))
        .send(&bad)
        .expect(cmd(1, 0, 1, "get pos"))
        .send(&good)
        .build();
    let mut d = Driver::new(t);
    let p = d.positions().await.unwrap();
    assert_eq!(p.inc, 45.0);
    assert_eq!(d.stats().garbled, 1);
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn a_reply_split_across_reads_is_reassembled() {
    let (t, h) = Script::new()
        .expect(cmd(2, 0, 1, "get temp"))
        .send(reply(2, 0, 1, true, false, None, "25.31"))
        .chunked(3)
        .build();
    let mut d = Driver::new(t);
    assert_eq!(d.temperature().await.unwrap(), 25.31);
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn a_truncated_reply_is_resynchronised_on_the_next_start_character() {
    let full = reply(2, 0, 1, true, false, None, "25.31");
    let (t, h) = Script::new()
        .expect(cmd(2, 0, 1, "get temp"))
        .send(&full[..12])
        .expect(cmd(2, 0, 1, "get temp"))
        .send(&full)
        .build();
    let mut d = Driver::new(t);
    assert_eq!(d.temperature().await.unwrap(), 25.31);
    assert_eq!(d.stats().noise, 1);
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn duplicated_and_late_replies_are_dropped_by_id() {
    let (t, h) = Script::new()
        .expect(cmd(2, 0, 1, "get temp"))
        .send(reply(2, 0, 1, true, false, None, "25.31"))
        .send(reply(2, 0, 1, true, false, None, "25.31"))
        .expect(cmd(2, 0, 2, "get temp"))
        .send(reply(2, 0, 2, true, false, None, "25.40"))
        .build();
    let mut d = Driver::new(t);
    assert_eq!(d.temperature().await.unwrap(), 25.31);
    assert_eq!(d.temperature().await.unwrap(), 25.40);
    assert_eq!(d.stats().stale, 1);
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn every_rejection_reason_becomes_a_typed_error_naming_the_command() {
    for reason in Rejection::ALL.into_iter().filter(|r| *r != Rejection::BadCrc) {
        let (t, h) = Script::new()
            .expect(cmd(1, 0, 1, "move geom 0 0 0 0"))
            .send(reply(1, 0, 1, false, false, None, reason.word()))
            .build();
        let mut d = Driver::new(t);
        let e = d.move_to(Pose::default()).await.unwrap_err();
        match &e {
            DriverError::Rejected {
                command,
                reason: r,
                reply,
            } => {
                assert_eq!(*r, reason);
                assert!(command.contains("move geom 0 0 0 0"));
                assert!(reply.contains(reason.word()));
            }
            other => panic!("{other}"),
        }
        h.finish().unwrap();
    }
}

#[tokio::test(start_paused = true)]
async fn badcrc_means_the_command_was_not_executed_and_is_sent_again() {
    let (t, h) = Script::new()
        .expect(cmd(2, 0, 1, "lamp on"))
        .send(reply(2, 0, 1, false, false, None, "BADCRC"))
        .expect(cmd(2, 0, 1, "lamp on"))
        .send(reply(2, 0, 1, true, false, Some(Warning::WW), "0"))
        .build();
    let mut d = Driver::new(t);
    d.lamp(true).await.unwrap();
    assert_eq!(d.stats().retries, 1);
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn a_lost_move_reply_is_followed_by_a_read_back_and_a_moving_axis_means_taken() {
    let (t, h) = Script::new()
        .expect(cmd(1, 0, 1, "move geom 30000 10000 0 0"))
        .expect(cmd(1, 0, 2, "get status"))
        .send(reply(1, 0, 2, true, true, None, "MOVING"))
        .expect(cmd(1, 0, 3, "get pos"))
        .send(reply(1, 0, 3, true, true, None, "20000 15000 0 0"))
        .send(alert(1, 0, None, "01"))
        .build();
    let mut d = Driver::new(t);
    d.move_to(Pose {
        inc: 30.0,
        rcv: 10.0,
        tilt: 0.0,
        rot: 0.0,
    })
    .await
    .unwrap();
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn a_lost_move_that_was_not_taken_is_re_issued_under_a_new_id() {
    let (t, h) = Script::new()
        .expect(cmd(1, 0, 1, "move geom 30000 10000 0 0"))
        .expect(cmd(1, 0, 2, "get status"))
        .send(reply(1, 0, 2, true, false, None, "READY"))
        .expect(cmd(1, 0, 3, "get pos"))
        .send(reply(1, 0, 3, true, false, None, "0 30000 0 0"))
        .expect(cmd(1, 0, 4, "move geom 30000 10000 0 0"))
        .send(reply(1, 0, 4, true, true, None, "0"))
        .send(alert(1, 0, None, "04"))
        .build();
    let mut d = Driver::new(t);
    d.move_to(Pose {
        inc: 30.0,
        rcv: 10.0,
        tilt: 0.0,
        rot: 0.0,
    })
    .await
    .unwrap();
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn a_lost_move_reply_with_the_axes_already_there_means_done() {
    let (t, h) = Script::new()
        .expect(cmd(1, 0, 1, "move geom 30000 10000 0 0"))
        .send(alert(1, 0, None, "01"))
        .expect(cmd(1, 0, 2, "get status"))
        .send(reply(1, 0, 2, true, false, None, "READY"))
        .expect(cmd(1, 0, 3, "get pos"))
        .send(reply(1, 0, 3, true, false, None, "29996 10004 -3 359998"))
        .build();
    let mut d = Driver::new(t);
    d.move_to(Pose {
        inc: 30.0,
        rcv: 10.0,
        tilt: 0.0,
        rot: 0.0,
    })
    .await
    .unwrap();
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn home_waits_for_its_alert_and_ignores_alerts_of_other_commands() {
    let (t, h) = Script::new()
        .expect(cmd(1, 0, 1, "home"))
        .send(reply(1, 0, 1, true, true, Some(Warning::WH), "0"))
        .send(alert(1, 0, None, "77"))
        .send(alert(1, 0, None, "01"))
        .build();
    let mut d = Driver::new(t);
    d.home().await.unwrap();
    assert!(d.is_homed());
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn a_lost_completion_alert_is_made_up_for_by_polling() {
    let (t, h) = Script::new()
        .expect(cmd(1, 0, 1, "home"))
        .send(reply(1, 0, 1, true, true, Some(Warning::WH), "0"))
        .expect(cmd(1, 0, 2, "get status"))
        .send(reply(1, 0, 2, true, true, Some(Warning::WH), "HOMING"))
        .expect(cmd(1, 0, 3, "get status"))
        .send(reply(1, 0, 3, true, false, None, "READY"))
        .build();
    let mut d = Driver::new(t);
    let start = Instant::now();
    d.home().await.unwrap();
    assert_eq!(start.elapsed(), Duration::from_secs(2));
    assert_eq!(d.stats().polls, 2);
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn a_limit_switch_alert_stops_the_move_with_a_typed_error() {
    let (t, h) = Script::new()
        .expect(cmd(1, 2, 1, "move abs 80000"))
        .send(reply(1, 2, 1, true, true, None, "0"))
        .send(alert(1, 2, Some(Warning::WL), "01 2"))
        .build();
    let mut d = Driver::new(t);
    let e = d.move_axis(2, 80.0).await.unwrap_err();
    assert!(matches!(e, DriverError::LimitHit { axis: 2, .. }), "{e}");
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn a_boot_banner_is_reported_as_a_device_reset() {
    let banner = DeviceMessage::Info(Info {
        device: 1,
        axis: 0,
        id: None,
        text: "BOOT GSP-SIM 1.0.0 SN0001".into(),
    })
    .encode();
    let (t, h) = Script::new()
        .expect(cmd(1, 0, 1, "get pos"))
        .send(banner)
        .send(alert(1, 0, Some(Warning::WH), "RESET"))
        .build();
    let mut d = Driver::new(t);
    let e = d.positions().await.unwrap_err();
    assert!(matches!(e, DriverError::DeviceReset { .. }), "{e}");
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn not_homed_after_homing_is_detected_as_a_reset() {
    let (t, h) = Script::new()
        .expect(cmd(1, 0, 1, "home"))
        .send(reply(1, 0, 1, true, true, Some(Warning::WH), "0"))
        .send(alert(1, 0, None, "01"))
        .expect(cmd(1, 0, 2, "get pos"))
        .send(reply(1, 0, 2, true, false, Some(Warning::WH), "0 30000 0 0"))
        .build();
    let mut d = Driver::new(t);
    d.home().await.unwrap();
    assert!(matches!(d.positions().await, Err(DriverError::DeviceReset { .. })));
    assert!(!d.is_homed());
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn a_lamp_failure_on_a_scan_is_a_typed_error() {
    let mut fetch = Script::new()
        .expect(cmd(2, 0, 1, "scan"))
        .send(reply(2, 0, 1, true, true, Some(Warning::FL), "0"))
        .send(alert(2, 0, Some(Warning::FL), "01"))
        .expect(cmd(2, 0, 2, "get scan"));
    let info = |text: String| {
        DeviceMessage::Info(Info {
            device: 2,
            axis: 0,
            id: Some(2),
            text,
        })
        .encode()
    };
    fetch = fetch.send(info("meta scan=01 t=100 avg=1 rng=0 T=25.00 sat=0 shutter=open".into()));
    fetch = fetch.send(info("d 0 1500 1501".into()));
    fetch = fetch.send(reply(2, 0, 2, true, false, Some(Warning::FL), "2"));
    let (t, h) = fetch.build();
    let mut d = Driver::new(t);
    let e = d.scan(Duration::from_millis(110)).await.unwrap_err();
    assert!(matches!(e, DriverError::LampFault { .. }), "{e}");
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn a_closed_transport_is_reported_as_such() {
    let (host, dev) = tokio::io::duplex(64);
    drop(dev);
    let mut d = Driver::new(host);
    let e = d.identify(1).await.unwrap_err();
    assert!(e.is_link_lost(), "{e}");
}

#[tokio::test(start_paused = true)]
async fn shutter_holder_exposure_wavelengths_and_stop_say_what_the_protocol_says() {
    let (t, h) = Script::new()
        .expect(cmd(2, 0, 1, "shutter close"))
        .send(reply(2, 0, 1, true, false, None, "0"))
        .expect(cmd(1, 0, 2, "holder white"))
        .send(reply(1, 0, 2, true, false, None, "0"))
        .expect(cmd(2, 0, 3, "set int 250"))
        .send(reply(2, 0, 3, true, false, None, "0"))
        .expect(cmd(2, 0, 4, "set avg 4"))
        .send(reply(2, 0, 4, true, false, None, "0"))
        .expect(cmd(2, 0, 5, "set range 1"))
        .send(reply(2, 0, 5, true, false, None, "0"))
        .expect(cmd(2, 0, 6, "get wl"))
        .send(reply(2, 0, 6, true, false, None, "380 10 41"))
        .expect(cmd(1, 0, 7, "get maxspeed"))
        .send(reply(1, 0, 7, false, false, None, "BADAXIS"))
        .expect(cmd(1, 0, 8, "move geom 30000 10000 0 0"))
        .send(reply(1, 0, 8, true, true, None, "0"))
        .expect(cmd(1, 0, 9, "stop"))
        .send(reply(1, 0, 9, true, false, Some(Warning::NI), "0"))
        .send(alert(1, 0, Some(Warning::NI), "08"))
        .build();
    let mut d = Driver::new(t);
    d.shutter(false).await.unwrap();
    d.holder(HolderSlot::White).await.unwrap();
    d.set_exposure(250, 4, 1).await.unwrap();
    assert_eq!(d.wavelengths().await.unwrap().all().len(), 41);
    assert!(matches!(
        d.get(GONIO, 0, "maxspeed").await,
        Err(DriverError::Rejected {
            reason: Rejection::BadAxis,
            ..
        })
    ));
    let id = d
        .start_move(Pose {
            inc: 30.0,
            rcv: 10.0,
            tilt: 0.0,
            rot: 0.0,
        })
        .await
        .unwrap();
    d.stop().await.unwrap();
    let e = d.wait_motion(id).await.unwrap_err();
    assert!(matches!(e, DriverError::Interrupted { .. }), "{e}");
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn the_alert_queue_keeps_the_newest_alerts_and_drops_the_oldest() {
    let mut s = Script::new().expect(cmd(1, 0, 1, "get id"));
    for i in 1..=300 {
        s = s.send(alert(2, 0, None, &format!("{:02} {i}", i % 100)));
    }
    let (t, h) = s
        .send(reply(1, 0, 1, true, false, None, "GSP-SIM 1.0.0 SN0001"))
        .build();
    let mut d = Driver::new(t);
    d.identify(1).await.unwrap();
    assert_eq!(d.queued_alerts(), ALERT_QUEUE);
    let kept: Vec<&str> = d.alerts.iter().map(|a| a.data.as_str()).collect();
    assert_eq!((kept[0], kept[ALERT_QUEUE - 1]), ("45 45", "00 300"));
    h.finish().unwrap();
}

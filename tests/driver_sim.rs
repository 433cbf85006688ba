//! The driver against the simulator on the in-memory transport.

use std::time::Duration;

use gonio::driver::DriverError;
use gonio::protocol::Rejection;
use gonio::protocol::command::{AxisState, GONIO, HolderSlot, LampState, Pose};
use gonio::sim::SimConfig;
use gonio::sim::config::{FaultConfig, FaultKind};
use tokio::time::Instant;

use crate::common::{measure_all, poses, prepare, scheduled, simulated};

#[tokio::test(start_paused = true)]
async fn a_measured_point_goes_home_warm_move_scan_fetch() {
    let mut d = simulated(SimConfig::default());
    assert_eq!(d.identify(1).await.unwrap().model, "GSP-SIM");
    assert_eq!(d.status(0).await.unwrap(), AxisState::NotRef);
    let start = Instant::now();
    prepare(&mut d).await.unwrap();
    assert!(
        start.elapsed() >= Duration::from_secs(900),
        "warm-up takes instrument time"
    );
    let target = Pose {
        inc: 45.0,
        rcv: 30.0,
        tilt: 0.0,
        rot: 90.0,
    };
    d.move_to(target).await.unwrap();
    let p = d.positions().await.unwrap();
    for (got, want) in p.as_array().into_iter().zip(target.as_array()) {
        assert!((got - want).abs() < 0.05, "{p:?}");
    }
    let scan = d.scan(Duration::from_millis(110)).await.unwrap();
    assert_eq!(scan.counts.len(), 41);
    assert_eq!((scan.int_ms, scan.avg, scan.range), (100, 1, 0));
    let wl = d.wavelengths().await.unwrap();
    assert_eq!((wl.first_nm, wl.step_nm, wl.count), (380.0, 10.0, 41));
    assert!((25.0..27.0).contains(&d.temperature().await.unwrap()));
}

#[tokio::test(start_paused = true)]
async fn dark_white_and_sample_scans_order_as_physics_says() {
    let mut d = simulated(SimConfig::default());
    prepare(&mut d).await.unwrap();
    d.move_to(Pose {
        inc: 45.0,
        rcv: 0.0,
        tilt: 0.0,
        rot: 0.0,
    })
    .await
    .unwrap();
    let nominal = Duration::from_millis(110);
    d.shutter(false).await.unwrap();
    let dark = d.scan(nominal).await.unwrap();
    assert!(dark.dark);
    d.shutter(true).await.unwrap();
    d.holder(HolderSlot::White).await.unwrap();
    let white = d.scan(nominal).await.unwrap();
    d.holder(HolderSlot::Sample).await.unwrap();
    let sample = d.scan(nominal).await.unwrap();
    for i in 0..41 {
        assert!(
            dark.counts[i] < sample.counts[i] && sample.counts[i] < white.counts[i],
            "channel {i}"
        );
    }
    // The rose silk reflects more red (700 nm) than blue (450 nm), relative to white.
    let rel = |i: usize| f64::from(sample.counts[i] - dark.counts[i]) / f64::from(white.counts[i] - dark.counts[i]);
    assert!(rel(32) > rel(7) * 1.5, "{} vs {}", rel(32), rel(7));
}

#[tokio::test(start_paused = true)]
async fn rejections_arrive_as_typed_errors() {
    let mut d = simulated(SimConfig::default());
    let e = d
        .move_to(Pose {
            inc: 30.0,
            rcv: 10.0,
            tilt: 0.0,
            rot: 0.0,
        })
        .await
        .unwrap_err();
    assert!(
        matches!(
            e,
            DriverError::Rejected {
                reason: Rejection::NoRef,
                ..
            }
        ),
        "{e}"
    );
    d.home().await.unwrap();
    let e = d.move_to(Pose::default()).await.unwrap_err();
    assert!(
        matches!(
            e,
            DriverError::Rejected {
                reason: Rejection::Occluded,
                ..
            }
        ),
        "{e}"
    );
    let e = d.move_axis(1, 86.0).await.unwrap_err();
    assert!(
        matches!(
            e,
            DriverError::Rejected {
                reason: Rejection::Limit,
                ..
            }
        ),
        "{e}"
    );
    let e = d.scan(Duration::from_millis(110)).await.unwrap_err();
    assert!(
        matches!(
            e,
            DriverError::Rejected {
                reason: Rejection::LampOff,
                ..
            }
        ),
        "{e}"
    );
    let e = d.set(GONIO, 0, "maxspeed", 1000).await.unwrap_err();
    assert!(
        matches!(
            e,
            DriverError::Rejected {
                reason: Rejection::BadAxis,
                ..
            }
        ),
        "{e}"
    );
}

#[tokio::test(start_paused = true)]
async fn settings_change_motion_and_read_back() {
    let mut d = simulated(SimConfig::default());
    d.home().await.unwrap();
    d.set(GONIO, 1, "maxspeed", 5000).await.unwrap();
    assert_eq!(d.get(GONIO, 1, "maxspeed").await.unwrap(), "5000");
    let start = Instant::now();
    d.move_axis(1, 40.0).await.unwrap();
    // 40° at 5°/s takes over 8 s instead of about 2.5 s.
    assert!(start.elapsed() > Duration::from_secs(8), "{:?}", start.elapsed());
}

#[tokio::test(start_paused = true)]
async fn with_alerts_off_completion_is_found_by_polling() {
    let mut d = simulated(SimConfig::default());
    d.set(GONIO, 0, "comm.alert", 0).await.unwrap();
    d.home().await.unwrap();
    assert!(d.stats().polls > 0);
    assert_eq!(d.status(0).await.unwrap(), AxisState::Ready);
}

#[tokio::test(start_paused = true)]
async fn a_limit_switch_stops_the_move_cleanly() {
    let cfg = scheduled(2, FaultKind::Limit);
    let mut d = simulated(cfg);
    d.home().await.unwrap();
    d.move_to(Pose {
        inc: 30.0,
        rcv: 10.0,
        tilt: 0.0,
        rot: 0.0,
    })
    .await
    .unwrap();
    let e = d
        .move_to(Pose {
            inc: 30.0,
            rcv: 70.0,
            tilt: 0.0,
            rot: 0.0,
        })
        .await
        .unwrap_err();
    assert!(matches!(e, DriverError::LimitHit { axis: 2, .. }), "{e}");
    assert_eq!(d.status(0).await.unwrap(), AxisState::Ready);
    assert!(!d.error_word(2).await.unwrap().names().is_empty());
}

#[tokio::test(start_paused = true)]
async fn a_lamp_failure_is_reported_and_the_lamp_state_says_fault() {
    let cfg = scheduled(2, FaultKind::Lamp);
    let mut d = simulated(cfg);
    prepare(&mut d).await.unwrap();
    d.move_to(Pose {
        inc: 30.0,
        rcv: 10.0,
        tilt: 0.0,
        rot: 0.0,
    })
    .await
    .unwrap();
    d.scan(Duration::from_millis(110)).await.unwrap();
    let e = d.scan(Duration::from_millis(110)).await.unwrap_err();
    assert!(matches!(e, DriverError::LampFault { .. }), "{e}");
    assert_eq!(d.lamp_state().await.unwrap(), LampState::Fault);
    let e = d.lamp(true).await.unwrap_err();
    assert!(
        matches!(
            e,
            DriverError::Rejected {
                reason: Rejection::Fault,
                ..
            }
        ),
        "{e}"
    );
}

#[tokio::test(start_paused = true)]
async fn a_saturated_scan_carries_the_flag() {
    let cfg = scheduled(1, FaultKind::Saturation);
    let mut d = simulated(cfg);
    prepare(&mut d).await.unwrap();
    d.move_to(Pose {
        inc: 30.0,
        rcv: 10.0,
        tilt: 0.0,
        rot: 0.0,
    })
    .await
    .unwrap();
    let s = d.scan(Duration::from_millis(110)).await.unwrap();
    assert_eq!(s.saturated, 5);
    assert_eq!(s.warning, Some(gonio::protocol::Warning::WS));
}

#[tokio::test(start_paused = true)]
async fn wire_faults_at_high_rates_change_nothing_that_is_measured() {
    let n = 150;
    let clean = {
        let mut d = simulated(SimConfig {
            seed: 42,
            ..SimConfig::default()
        });
        prepare(&mut d).await.unwrap();
        let (scans, resets) = measure_all(&mut d, &poses(n)).await;
        assert_eq!(resets, 0);
        assert_eq!(d.stats().retries, 0);
        scans
    };
    let faulty_cfg = SimConfig {
        seed: 42,
        faults: FaultConfig::wire(0.02),
        ..SimConfig::default()
    };
    let mut d = simulated(faulty_cfg);
    prepare(&mut d).await.unwrap();
    let (faulty, _) = measure_all(&mut d, &poses(n)).await;
    let stats = d.stats();
    assert!(
        stats.retries > 20 && stats.garbled > 5 && stats.noise > 3,
        "faults were injected: {stats:?}"
    );
    assert_eq!(faulty.len(), clean.len());
    for (i, (a, b)) in clean.iter().zip(&faulty).enumerate() {
        assert_eq!(a.counts, b.counts, "scan {i} differs");
    }
}

#[tokio::test(start_paused = true)]
async fn device_resets_are_detected_re_homed_and_the_sequence_completes() {
    let cfg = SimConfig {
        seed: 7,
        faults: FaultConfig {
            reset: 0.02,
            ..FaultConfig::default()
        },
        ..SimConfig::default()
    };
    let mut d = simulated(cfg);
    prepare(&mut d).await.unwrap();
    let ps = poses(60);
    let (scans, resets) = measure_all(&mut d, &ps).await;
    assert!(resets >= 1, "at 2 % per command some resets occur");
    assert_eq!(scans.len(), ps.len());
    let p = d.positions().await.unwrap();
    assert!((p.inc - ps[ps.len() - 1].inc).abs() < 0.05);
}

#[tokio::test(start_paused = true)]
async fn stop_interrupts_a_move_where_it_is() {
    let mut d = simulated(SimConfig::default());
    d.home().await.unwrap();
    let id = d
        .start_move(Pose {
            inc: 80.0,
            rcv: 80.0,
            tilt: 0.0,
            rot: 180.0,
        })
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_secs(1)).await;
    d.stop().await.unwrap();
    assert!(matches!(d.wait_motion(id).await, Err(DriverError::Interrupted { .. })));
    let p = d.positions().await.unwrap();
    assert!(p.inc > 1.0 && p.inc < 79.0, "{p:?}");
    assert_eq!(d.status(0).await.unwrap(), AxisState::Ready);
}

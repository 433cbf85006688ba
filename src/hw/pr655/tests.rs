//! The PR-655 driver against scripted conversations (literal bytes) and
//! against the simulator end to end.

use super::*;
use crate::hw::Detector;
use crate::transport::mock::Script;

/// The quoted `D120` reply.
const RANGE_REPLY: &str = "00000,101,0.00,380,780,4,256,7,247\r\n";

/// A spectrum whose value at each wavelength is nm/1000, as the instrument writes it.
fn ramp(code: &str) -> String {
    let mut s = format!("{code},0,7.800e+02,2.320e+02\r\n");
    for nm in (380..=780).step_by(4) {
        s.push_str(&format!("{nm},{:.3}e-01\r\n", nm as f64 / 100.0));
    }
    s
}

fn connected() -> Script {
    Script::new()
        .expect("PHOTO")
        .send("REMOTE MODE\r\n")
        .expect("D120\r")
        .send(RANGE_REPLY)
        .expect("D120\r")
        .send(RANGE_REPLY)
}

#[tokio::test(start_paused = true)]
async fn the_handshake_and_the_quoted_queries_go_byte_for_byte_and_are_read_twice() {
    let (t, h) = connected()
        .expect("D111\r")
        .send("00000,PR-655\r\n")
        .expect("D111\r")
        .send("00000,PR-655\r\n")
        .expect("D110\r")
        .send("00000,67065106\r\n")
        .expect("D110\r")
        .send("00000,67065106\r\n")
        .build();
    let mut d = Pr655::new(t, "radiometer");
    let start = Instant::now();
    assert_eq!(d.identify().await.unwrap(), "PR-655 serial 67065106");
    assert_eq!(d.range(), Some(SpectralRange::PR655));
    // PHOTO and three commands of five characters twice, each 10 ms after
    // the one before, after making sure nothing stale is waiting.
    assert_eq!(start.elapsed(), QUIET + CHAR_GAP * (5 + 30 - 1));
    assert_eq!(d.stats(), Pr655Stats::default());
    assert!(d.self_darkening());
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn m5_is_confirmed_by_d5_and_resampled_to_the_session_grid() {
    let (t, h) = connected()
        .expect("M5\r")
        .send(ramp("00000"))
        .expect("D5\r")
        .send(ramp("00000"))
        .build();
    let mut d = Pr655::new(t, "radiometer");
    let s = d.measure().await.unwrap();
    assert_eq!(s.unit, SpectrumUnit::Radiance);
    assert_eq!(s.values.len(), GRID_POINTS);
    for (i, v) in s.values.iter().enumerate() {
        assert!((v - grid_nm(i) / 1000.0).abs() < 1e-12, "{i}: {v}");
    }
    assert_eq!(s.saturated, 0);
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn m0_holds_the_spectrum_and_d5_fetches_it_read_twice() {
    let (t, h) = connected()
        .expect("M0\r")
        .send("00000\r\n")
        .expect("D5\r")
        .send(ramp("00000"))
        .expect("D5\r")
        .send(ramp("00000"))
        .expect("M0\r")
        .send("-0002\r\n")
        .expect("D5\r")
        .send(ramp("-0002"))
        .expect("D5\r")
        .send(ramp("-0002"))
        .expect("M0\r")
        .send("00000\r\n")
        .expect("D5\r")
        .send("-2000\r\n")
        .expect("D5\r")
        .send("-2000\r\n")
        .build();
    let mut d = Pr655::new(t, "radiometer");
    assert!(d.holds_spectrum());
    assert!(d.expose().await.unwrap(), "a clean exposure");
    let s = d.fetch().await.unwrap().unwrap();
    assert!((s.values[0] - 0.38).abs() < 1e-12);
    assert_eq!(s.saturated, 0);
    // The time of `M0` alone (three characters, 10 ms apart, and an immediate reply).
    assert!(s.int_ms < 100.0, "{}", s.int_ms);
    // An overload is not clean, and its clipped spectrum still comes.
    assert!(!d.expose().await.unwrap());
    assert_eq!(d.fetch().await.unwrap().unwrap().saturated, 1);
    // `-2000`: the instrument forgot the measurement (it reset since `M0`).
    assert!(d.expose().await.unwrap());
    assert!(d.fetch().await.unwrap().is_none());
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn a_garbled_spectrum_is_read_again_until_two_reads_agree() {
    let good = ramp("00000");
    let mut digit = good.clone().into_bytes();
    digit[40] ^= 1; // a digit of the first point: still a number
    let mut header = good.clone().into_bytes();
    header[3] ^= 4; // 00000 → 00040: an undocumented code
    let (t, h) = connected()
        .expect("M5\r")
        .send(&digit)
        .expect("D5\r")
        .send(&header)
        .expect("D5\r")
        .send(&good)
        .expect("D5\r")
        .send(&good)
        .build();
    let mut d = Pr655::new(t, "radiometer");
    let s = d.measure().await.unwrap();
    assert!((s.values[0] - 0.38).abs() < 1e-12);
    assert_eq!(d.stats().garbled, 2);
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn a_lost_m5_reply_is_found_by_a_probe_and_read_with_d5_not_measured_again() {
    let (t, h) = connected()
        .expect("M5\r")
        .expect("X\r")
        .send("-1000\r\n")
        .expect("PHOTO")
        .expect("\r")
        .send("-1000\r\n")
        .expect("D5\r")
        .send(ramp("00000"))
        .expect("D5\r")
        .send(ramp("00000"))
        .build();
    let mut d = Pr655::new(t, "radiometer");
    let start = Instant::now();
    d.measure().await.unwrap();
    // Found out within a probe's period, not after the longest exposure.
    assert!(start.elapsed() >= PROBE_EVERY && start.elapsed() < MEASURE_TIMEOUT / 4);
    assert_eq!((d.stats().lost, d.stats().resets, d.stats().probes_answered), (1, 0, 1));
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn a_long_measurement_outlasts_the_probes_it_ignores() {
    let (t, h) = connected()
        .expect("M5\r")
        .expect("X\r")
        .expect("X\r")
        .send(ramp("00000"))
        .expect("D5\r")
        .send(ramp("00000"))
        .build();
    let mut d = Pr655::new(t, "radiometer");
    d.measure().await.unwrap();
    assert_eq!((d.stats().lost, d.stats().probes_answered), (0, 0));
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn after_a_reset_the_driver_reenters_remote_mode_and_asks_again() {
    let (t, h) = connected()
        .expect("D111\r")
        .expect("PHOTO")
        .send("REMOTE MODE\r\n")
        .expect("D111\r")
        .send("00000,PR-655\r\n")
        .expect("D111\r")
        .send("00000,PR-655\r\n")
        .expect("D110\r")
        .send("00000,67065106\r\n")
        .expect("D110\r")
        .send("00000,67065106\r\n")
        .build();
    let mut d = Pr655::new(t, "radiometer");
    d.identify().await.unwrap();
    assert_eq!((d.stats().lost, d.stats().resets), (1, 1));
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn weak_light_is_a_rejection_in_words_and_overload_a_saturated_spectrum() {
    let (t, h) = connected()
        .expect("M5\r")
        .send("-0008\r\n")
        .expect("D5\r")
        .send("-0008\r\n")
        .expect("M5\r")
        .send(ramp("-0002"))
        .expect("D5\r")
        .send(ramp("-0002"))
        .expect("M5\r")
        .send("-1000\r\n")
        .expect("M5\r")
        .send(ramp("00000"))
        .expect("D5\r")
        .send(ramp("00000"))
        .build();
    let mut d = Pr655::new(t, "radiometer");
    let e = d.measure().await.unwrap_err();
    assert!(matches!(e, DeviceError::Rejected { .. }), "{e}");
    assert_eq!(
        e.to_string(),
        "radiometer: `M5` refused: -8 (weak light: too little to measure)"
    );
    assert_eq!(d.measure().await.unwrap().saturated, 1);
    // An M5 the instrument did not get whole (-1000) is sent again, not read with D5.
    d.measure().await.unwrap();
    h.finish().unwrap();
}

#[tokio::test(start_paused = true)]
async fn a_silent_instrument_is_a_timeout_naming_photo() {
    let (t, h) = Script::new()
        .expect("PHOTO")
        .expect("\r")
        .expect("PHOTO")
        .expect("\r")
        .expect("PHOTO")
        .expect("\r")
        .build();
    let mut d = Pr655::new(t, "radiometer");
    let e = d.identify().await.unwrap_err();
    assert!(e.is_link_lost());
    assert!(e.to_string().starts_with("radiometer: `PHOTO`: no reply"), "{e}");
    h.finish().unwrap();
}

#[test]
fn interpolation_covers_the_range_and_nothing_outside() {
    let r = SpectralRange::PR655;
    let v: Vec<f64> = (0..101).map(|i| r.nm(i)).collect();
    assert_eq!(interpolate(&r, &v, 390.0), Some(390.0));
    assert_eq!(interpolate(&r, &v, 780.0), Some(780.0));
    assert_eq!(interpolate(&r, &v, 781.0), None);
    assert_eq!(interpolate(&r, &v, 379.0), None);
}

mod end_to_end {
    use super::*;
    use crate::protocol::command::HolderSlot;
    use crate::sim::SimConfig;
    use crate::sim::rig::pr655::Pr655 as SimPr655;
    use crate::sim::rig::{Bench, DeviceFaults, SharedBench, lock, serve_device};
    use crate::transport::memory;

    fn rig(faults: DeviceFaults, seed: u64) -> (Pr655<tokio::io::DuplexStream>, SharedBench) {
        let cfg = SimConfig {
            seed,
            ..SimConfig::default()
        };
        let mut b = Bench::new(&cfg);
        b.set_holder(Some(HolderSlot::White));
        let bench = b.shared();
        let mut dev = SimPr655::new(bench.clone(), faults, seed, 1);
        let (host, device) = memory::pair();
        let origin = Instant::now();
        tokio::spawn(async move { serve_device(&mut dev, origin, device).await });
        (Pr655::new(host, "radiometer"), bench)
    }

    #[tokio::test(start_paused = true)]
    async fn the_white_standard_at_normal_incidence_is_the_bench_radiance_within_the_noise() {
        let (mut d, bench) = rig(DeviceFaults::default(), 11);
        assert_eq!(d.identify().await.unwrap(), "PR-655 serial 67065106");
        let truth: Vec<f64> = (0..GRID_POINTS).map(|i| lock(&bench).radiance(grid_nm(i))).collect();
        let s = d.measure().await.unwrap();
        for (i, (v, l)) in s.values.iter().zip(&truth).enumerate() {
            assert!((v / l - 1.0).abs() < 0.03, "{} nm: {v} vs {l}", grid_nm(i));
        }
        assert_eq!(s.saturated, 0);
        assert!((100.0..2000.0).contains(&s.int_ms), "{}", s.int_ms);
        assert_eq!(d.stats(), Pr655Stats::default());
    }

    /// Five spectra by `M5`, or `held` by `M0` and fetched by `D5` (one lost
    /// to a reset measured whole).
    async fn spectra(faults: DeviceFaults, seed: u64, held: bool) -> (Vec<Vec<f64>>, Pr655Stats) {
        let (mut d, _bench) = rig(faults, seed);
        d.identify().await.unwrap();
        let mut out = Vec::new();
        for _ in 0..5 {
            let s = if held {
                d.expose().await.unwrap();
                d.fetch().await.unwrap()
            } else {
                None
            };
            let s = match s {
                Some(s) => s,
                None => d.measure().await.unwrap(),
            };
            out.push(s.values);
        }
        (out, d.stats())
    }

    #[tokio::test(start_paused = true)]
    async fn lost_and_garbled_replies_at_20_percent_measure_what_a_clean_run_does_held_or_not() {
        for held in [false, true] {
            let mut spoilt = Pr655Stats::default();
            for seed in 1..=8 {
                let (clean, _) = spectra(DeviceFaults::default(), seed, false).await;
                if held {
                    assert_eq!(clean, spectra(DeviceFaults::default(), seed, true).await.0);
                }
                let (faulty, stats) = spectra(
                    DeviceFaults {
                        lose: 0.1,
                        garble: 0.1,
                        ..DeviceFaults::default()
                    },
                    seed,
                    held,
                )
                .await;
                assert_eq!(clean, faulty, "seed {seed}, held {held}: {stats:?}");
                spoilt.lost += stats.lost;
                spoilt.garbled += stats.garbled;
            }
            assert!(spoilt.lost > 10 && spoilt.garbled > 10, "held {held}: {spoilt:?}");
        }
    }

    #[tokio::test(start_paused = true)]
    async fn resets_are_recovered_from_by_reentering_remote_mode_held_or_not() {
        for held in [false, true] {
            let mut resets = 0;
            for seed in 1..=8 {
                let faults = DeviceFaults {
                    reset: 0.1,
                    ..DeviceFaults::default()
                };
                let (spectra, stats) = spectra(faults, seed, held).await;
                assert_eq!(spectra.len(), 5);
                resets += stats.resets;
            }
            assert!(resets > 5, "held {held}: {resets}");
        }
    }
}

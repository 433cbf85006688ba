//! Property tests of the codec: round trips, and arbitrary bytes never panic the decoder.

use gonio::protocol::message::{Alert, Info};
use gonio::protocol::{DEVICE_STARTS, DeviceMessage, Frame, Framer, HOST_STARTS, Reply, Request, Warning};
use proptest::prelude::*;

fn word() -> impl Strategy<Value = String> {
    "[a-z][a-z0-9.]{0,7}"
}

fn data() -> impl Strategy<Value = String> {
    prop::collection::vec("[A-Z0-9.-]{1,6}", 1..6).prop_map(|v| v.join(" "))
}

fn warning() -> impl Strategy<Value = Option<Warning>> {
    prop::option::of(prop::sample::select(Warning::ALL.to_vec()))
}

proptest! {
    #[test]
    fn requests_round_trip(device in 0u8..3, axis in 0u8..5, id in prop::option::of(0u8..100), words in prop::collection::vec(word(), 1..4)) {
        let r = Request::new(device, axis, id, words.join(" "));
        let line = r.encode();
        prop_assert!(line.len() <= gonio::protocol::MAX_LINE);
        let back = Request::decode(line.trim_end()).unwrap();
        prop_assert_eq!((back.device, back.axis, back.id, back.words), (device, axis, id, r.words));
    }

    #[test]
    fn device_lines_round_trip(device in 1u8..3, axis in 0u8..5, id in prop::option::of(0u8..100),
                               accepted: bool, busy: bool, w in warning(), d in data(), kind in 0u8..3) {
        let m = match kind {
            0 => DeviceMessage::Reply(Reply { device, axis, id, accepted, busy, warning: w, data: d }),
            1 => DeviceMessage::Info(Info { device, axis, id, text: format!("d {d}") }),
            _ => DeviceMessage::Alert(Alert { device, axis, busy, warning: w, data: d }),
        };
        let line = m.encode();
        prop_assert_eq!(DeviceMessage::decode(line.trim_end()).unwrap(), m);
    }

    #[test]
    fn any_bytes_never_panic_the_decoder(bytes in prop::collection::vec(any::<u8>(), 0..400), split in 0usize..400) {
        for starts in [DEVICE_STARTS, HOST_STARTS] {
            let mut f = Framer::new(starts);
            let cut = split.min(bytes.len());
            let mut frames = f.push(&bytes[..cut]);
            frames.extend(f.push(&bytes[cut..]));
            for fr in frames {
                if let Frame::Line(l) = fr {
                    prop_assert!(l.len() <= gonio::protocol::MAX_LINE);
                    let _ = DeviceMessage::decode(&l);
                    let _ = Request::decode(&l);
                }
            }
        }
    }

    #[test]
    fn lines_survive_any_split_and_leading_garbage(garbage in "[a-z ]{0,20}", cut in 0usize..60) {
        let m = DeviceMessage::Reply(Reply { device: 1, axis: 0, id: Some(7), accepted: true, busy: false, warning: None, data: "45000 30000 0 0".into() });
        let mut bytes = garbage.into_bytes();
        bytes.extend(m.encode().into_bytes());
        let cut = cut.min(bytes.len());
        let mut f = Framer::new(DEVICE_STARTS);
        let mut frames = f.push(&bytes[..cut]);
        frames.extend(f.push(&bytes[cut..]));
        let lines: Vec<_> = frames.into_iter().filter_map(|fr| match fr { Frame::Line(l) => Some(l), _ => None }).collect();
        prop_assert_eq!(lines.len(), 1);
        prop_assert_eq!(DeviceMessage::decode(&lines[0]).unwrap(), m);
    }
}

mod plan {
    use std::collections::BTreeSet;

    use gonio::sweep::plan::{ANGLE_EPS, AngleSet, HOME, PlanError, SweepConfig};
    use gonio::units::{closest_approach, phase_angle};
    use proptest::prelude::*;

    fn grid(lo: i32, hi: i32, max: usize) -> impl Strategy<Value = Vec<f64>> {
        prop::collection::btree_set(lo..=hi, 1..max).prop_map(|s| s.into_iter().map(f64::from).collect())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn planned_points_are_in_limits_clear_of_the_source_and_exactly_the_grid(
            incs in grid(0, 85, 6), views in grid(-85, 85, 30), orients in grid(0, 359, 4), margin in 0.0f64..3.0,
        ) {
            let mut c = SweepConfig::default();
            c.geometry.incidence_deg = AngleSet::List(incs.clone());
            c.geometry.view_deg = AngleSet::List(views.clone());
            c.geometry.orientation_deg = AngleSet::List(orients.clone());
            c.geometry.occlusion_margin_deg = margin;
            c.geometry.detour_tilt_deg = 5.0 + margin + 2.0;
            let clear = 5.0 + margin;
            let plan = match c.plan() {
                Ok(p) => p,
                Err(PlanError::AllOccluded(n)) => {
                    prop_assert_eq!(n, incs.len() * views.len() * orients.len());
                    return Ok(());
                }
                Err(e) => return Err(TestCaseError::fail(e.to_string())),
            };
            prop_assert_eq!(plan.steps.len() + plan.skipped.len(), incs.len() * views.len() * orients.len());
            let mut at = HOME;
            let mut seen = BTreeSet::new();
            for s in &plan.steps {
                let p = s.point;
                prop_assert!((0.0..=85.0).contains(&p.inc) && (-85.0..=85.0).contains(&p.rcv));
                prop_assert!(phase_angle(p.inc, p.rcv, 0.0) >= clear - ANGLE_EPS);
                for w in s.via.iter().chain(std::iter::once(&p.pose())) {
                    prop_assert!(closest_approach(&at, w) >= clear - ANGLE_EPS);
                    at = *w;
                }
                prop_assert!(seen.insert(p.key()), "measured twice: {:?}", p);
            }
            let mut expected = BTreeSet::new();
            for &orientation in &orients {
                for &inc in &incs {
                    for &rcv in &views {
                        if phase_angle(inc, rcv, 0.0) >= clear - ANGLE_EPS {
                            expected.insert(gonio::sweep::plan::Point { orientation, inc, rcv }.key());
                        }
                    }
                }
            }
            prop_assert_eq!(seen, expected);
            prop_assert!(plan.motion_s <= plan.naive_motion_s + 1e-9);
        }
    }
}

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

//! Property tests of the framing and the messages: round trips, the decoder on noise, and single-byte
//! corruption. Seeds are fixed so every run checks the same cases.

use firmware_protocol::frame::{Decoder, Frame, FrameKind};
use firmware_protocol::{
    ChannelStatus, DeviceError, Fault, Identity, Levels, Reply, Request, Status, Strobe,
};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

fn config(cases: u32) -> Config {
    Config {
        cases,
        rng_seed: RngSeed::Fixed(2006),
        failure_persistence: None,
        ..Config::default()
    }
}

fn levels(max_len: usize) -> impl Strategy<Value = Levels> {
    prop::collection::vec(0u8..=15, 1..=max_len).prop_map(|v| Levels::from_slice(&v).unwrap())
}

fn fault() -> impl Strategy<Value = Fault> {
    prop_oneof![
        Just(Fault::None),
        Just(Fault::OpenCircuit),
        Just(Fault::Short),
        Just(Fault::ReversePolarity),
        Just(Fault::OverTemperature)
    ]
}

fn request() -> impl Strategy<Value = Request> {
    let strobe = (1usize..=5, 1usize..=8).prop_flat_map(|(n, k)| {
        prop::collection::vec(prop::collection::vec(0u8..=15, n), k).prop_map(|ps| {
            Strobe::from_patterns(
                &ps.iter()
                    .map(|p| Levels::from_slice(p).unwrap())
                    .collect::<Vec<_>>(),
            )
            .unwrap()
        })
    });
    prop_oneof![
        Just(Request::Identify),
        (any::<u8>(), any::<u8>())
            .prop_map(|(channel, level)| Request::SetLevel { channel, level }),
        levels(8).prop_map(Request::SetAll),
        Just(Request::GetLevels),
        Just(Request::AllOff),
        Just(Request::Status),
        (any::<u32>(), prop::option::of(levels(8)))
            .prop_map(|(timeout_ms, safe)| Request::Watchdog { timeout_ms, safe }),
        strobe.prop_map(Request::StrobeArm),
        Just(Request::StrobeStop),
        Just(Request::StrobeStep),
        (any::<u8>(), any::<u8>()).prop_map(|(channel, max)| Request::SetMax { channel, max }),
        Just(Request::SaveDefaults),
    ]
}

fn device_error() -> impl Strategy<Value = DeviceError> {
    prop_oneof![
        Just(DeviceError::UnknownCommand),
        Just(DeviceError::BadArguments),
        any::<u8>().prop_map(|channel| DeviceError::NoSuchChannel { channel }),
        (any::<u8>(), any::<u8>(), any::<u8>()).prop_map(|(channel, level, max)| {
            DeviceError::LevelAboveMax {
                channel,
                level,
                max,
            }
        }),
        (any::<u8>(), any::<u8>())
            .prop_map(|(got, expected)| DeviceError::ChannelCount { got, expected }),
        (any::<u8>(), fault())
            .prop_map(|(channel, fault)| DeviceError::ChannelFaulted { channel, fault }),
        Just(DeviceError::StorageFailed),
        Just(DeviceError::StrobeNotArmed),
    ]
}

fn reply() -> impl Strategy<Value = Reply> {
    let identity = (
        "[A-Za-z0-9._-]{1,16}",
        any::<[u8; 3]>(),
        any::<u8>(),
        any::<u8>(),
        levels(8),
    )
        .prop_map(|(m, fw, p, s, max)| Reply::Identity(Identity::new(&m, fw, p, s, max).unwrap()));
    let status = (
        any::<u8>(),
        any::<u8>(),
        any::<u16>(),
        prop::collection::vec((0u8..=15, 0u16..=9999, fault()), 0..=8),
    )
        .prop_map(|(flags, next, rx, ch)| {
            let ch: Vec<ChannelStatus> = ch
                .into_iter()
                .map(|(level, current_ma, fault)| ChannelStatus {
                    level,
                    current_ma,
                    fault,
                })
                .collect();
            Reply::Status(Status::new(flags, next, rx, &ch).unwrap())
        });
    let ack = prop::sample::select(&b"SAOWTXKMD"[..]).prop_map(|cmd| Reply::Ack { cmd });
    let refused = (prop::sample::select(&b"ISAGOQWTXKMD"[..]), device_error())
        .prop_map(|(cmd, error)| Reply::Refused { cmd, error });
    prop_oneof![
        identity,
        levels(8).prop_map(Reply::Levels),
        status,
        ack,
        refused
    ]
}

/// Every frame the decoder yields for `bytes`.
fn decode(bytes: &[u8]) -> Vec<Frame> {
    let mut d = Decoder::new();
    bytes
        .iter()
        .filter_map(|&b| d.push(b))
        .filter_map(Result::ok)
        .collect()
}

proptest! {
    #![proptest_config(config(512))]

    #[test]
    fn requests_round_trip(req in request(), addr in any::<u8>(), seq in any::<u8>()) {
        let frame = req.to_frame(addr, seq).unwrap();
        let got = decode(frame.encode().as_bytes());
        prop_assert_eq!(got.len(), 1);
        prop_assert_eq!((got[0].kind, got[0].addr, got[0].seq), (FrameKind::Request, addr, seq));
        prop_assert_eq!(Request::from_frame(&got[0]), Ok(req));
    }

    #[test]
    fn replies_round_trip(rep in reply(), addr in any::<u8>(), seq in any::<u8>()) {
        let frame = rep.to_frame(addr, seq).unwrap();
        let got = decode(frame.encode().as_bytes());
        prop_assert_eq!(got.len(), 1);
        prop_assert_eq!(got[0].kind, FrameKind::Reply);
        prop_assert_eq!(Reply::from_frame(&got[0]), Ok(rep));
    }

    #[test]
    fn random_bytes_never_panic_and_yield_no_frame(bytes in prop::collection::vec(any::<u8>(), 0..2000)) {
        prop_assert!(decode(&bytes).is_empty());
    }

    #[test]
    fn frames_between_noise_come_out_exactly_and_in_order(
        parts in prop::collection::vec((prop::collection::vec(any::<u8>(), 0..40), request(), any::<u8>()), 1..12)
    ) {
        // Noise may leave the decoder inside a bogus frame; the next start character resynchronises.
        let mut bytes = Vec::new();
        let mut sent = Vec::new();
        for (noise, req, seq) in &parts {
            bytes.extend_from_slice(noise);
            let f = req.to_frame(1, *seq).unwrap();
            bytes.extend_from_slice(f.encode().as_bytes());
            sent.push(f);
        }
        prop_assert_eq!(decode(&bytes), sent);
    }

    #[test]
    fn any_single_corrupted_byte_is_rejected(req in request(), seq in any::<u8>(), pos in any::<prop::sample::Index>(), x in 1u8..=255) {
        let line = req.to_frame(0, seq).unwrap().encode();
        let mut bytes = line.as_bytes().to_vec();
        let i = pos.index(bytes.len());
        bytes[i] ^= x;
        prop_assert!(decode(&bytes).is_empty(), "corrupted byte {} -> {:?}", i, bytes.escape_ascii().to_string());
    }

    #[test]
    fn decoded_requests_come_from_valid_lines(bytes in prop::collection::vec(prop::sample::select(&b"@#0123456789ABCDEFSAGOQ,*\r\n"[..]), 0..400)) {
        // Noise made of the protocol's own characters: whatever decodes must re-encode to exactly
        // the bytes it came from (it was a complete, well-formed frame in the noise).
        let mut d = Decoder::new();
        let mut start = 0;
        for (i, &b) in bytes.iter().enumerate() {
            if b == b'@' || b == b'#' { start = i; }
            if let Some(Ok(f)) = d.push(b) {
                let line = f.encode();
                prop_assert_eq!(line.as_bytes(), &bytes[start..=i]);
            }
        }
    }
}

/// Exhaustive single-byte substitution on a fixed set of frames: every position, every other value.
#[test]
fn every_substitution_of_every_byte_is_rejected() {
    let requests = [
        Request::Identify,
        Request::SetLevel {
            channel: 2,
            level: 15,
        },
        Request::SetAll(Levels::from_slice(&[15, 0, 7, 3, 12]).unwrap()),
        Request::Watchdog {
            timeout_ms: 1500,
            safe: Some(Levels::from_slice(&[0, 0, 0, 0, 4]).unwrap()),
        },
        Request::StrobeArm(
            Strobe::from_patterns(&[
                Levels::from_slice(&[15, 0, 0, 0, 0]).unwrap(),
                Levels::from_slice(&[0, 15, 0, 0, 0]).unwrap(),
            ])
            .unwrap(),
        ),
    ];
    let mut checked = 0;
    for (k, req) in requests.iter().enumerate() {
        for seq in [0u8, 0x5A, 0xFF] {
            let line = req.to_frame(k as u8, seq).unwrap().encode();
            for i in 0..line.len() {
                for v in 0..=255u8 {
                    if v == line.as_bytes()[i] {
                        continue;
                    }
                    let mut bytes = line.as_bytes().to_vec();
                    bytes[i] = v;
                    assert!(
                        decode(&bytes).is_empty(),
                        "{:?} with byte {i} = {v:#04x}",
                        line
                    );
                    checked += 1;
                }
            }
        }
    }
    assert!(checked > 10_000);
}

struct Dark;

impl firmware_protocol::Channels for Dark {
    fn count(&self) -> u8 {
        5
    }
    fn apply(&mut self, _: u8, _: u8) {}
    fn current_ma(&mut self, _: u8) -> u16 {
        0
    }
    fn fault(&mut self, _: u8) -> Fault {
        Fault::None
    }
}

proptest! {
    #![proptest_config(config(256))]

    /// The fuzz target's device property on stable: on any bytes (noise mixed with real requests) the
    /// device never panics and every reply it sends is one valid reply frame.
    #[test]
    fn the_device_answers_only_with_valid_replies(
        parts in prop::collection::vec((prop::collection::vec(any::<u8>(), 0..30), request()), 0..10)
    ) {
        let mut device = firmware_protocol::Device::new(
            firmware_protocol::DeviceConfig::default(), Dark, firmware_protocol::device::NoStorage, 0);
        let mut bytes = Vec::new();
        let mut requests = 0;
        for (seq, (noise, req)) in parts.iter().enumerate() {
            bytes.extend_from_slice(noise);
            bytes.extend_from_slice(req.to_frame(0, seq as u8).unwrap().encode().as_bytes());
            requests += 1;
        }
        let mut replies = 0;
        for (t, &b) in bytes.iter().enumerate() {
            if let Some(reply) = device.feed(b, t as u32) {
                let frames = decode(reply);
                prop_assert_eq!(frames.len(), 1);
                prop_assert!(Reply::from_frame(&frames[0]).is_ok());
                replies += 1;
            }
        }
        // Each request follows its noise intact, so each is answered exactly once.
        prop_assert_eq!(replies, requests);
    }
}

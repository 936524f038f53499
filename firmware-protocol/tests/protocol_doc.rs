//! The wire examples in PROTOCOL.md are real: every example line decodes with a valid CRC and parses
//! as the message its letter says.

use firmware_protocol::frame::{Decoder, FrameKind};
use firmware_protocol::{Reply, Request};

#[test]
fn every_example_in_protocol_md_is_a_valid_frame() {
    let doc = include_str!("../PROTOCOL.md");
    let mut checked = 0;
    let mut in_block = false;
    for line in doc.lines() {
        if line.starts_with("```") {
            in_block = !in_block;
            continue;
        }
        if !in_block || !(line.starts_with('@') || line.starts_with('#')) || !line.contains('*') {
            continue;
        }
        let mut d = Decoder::new();
        let mut frame = None;
        for &b in line.as_bytes().iter().chain(b"\r\n") {
            if let Some(r) = d.push(b) {
                frame = Some(r.unwrap_or_else(|e| panic!("{line}: {e}")));
            }
        }
        let f = frame.unwrap_or_else(|| panic!("{line}: no frame"));
        match f.kind {
            FrameKind::Request => {
                // `Z` is the example of an unknown command.
                if f.cmd != b'Z' {
                    Request::from_frame(&f).unwrap_or_else(|e| panic!("{line}: {e}"));
                }
            }
            FrameKind::Reply => {
                Reply::from_frame(&f).unwrap_or_else(|e| panic!("{line}: {e}"));
            }
        }
        checked += 1;
    }
    assert!(checked >= 36, "only {checked} examples found");
}

struct Five;

impl firmware_protocol::Channels for Five {
    fn count(&self) -> u8 {
        5
    }
    fn apply(&mut self, _: u8, _: u8) {}
    fn current_ma(&mut self, _: u8) -> u16 {
        0
    }
    fn fault(&mut self, _: u8) -> firmware_protocol::Fault {
        firmware_protocol::Fault::None
    }
}

#[test]
fn the_reference_device_answers_the_examples_exactly() {
    use firmware_protocol::device::{Device, DeviceConfig, RamStorage};
    let doc = include_str!("../PROTOCOL.md");
    let lines: Vec<&str> = doc
        .lines()
        .filter(|l| (l.starts_with('@') || l.starts_with('#')) && l.contains('*'))
        .collect();
    let mut device = Device::new(DeviceConfig::default(), Five, RamStorage::default(), 0);
    let mut checked = 0;
    for pair in lines.chunks(2) {
        let [req, rep] = pair else {
            panic!("unpaired example {pair:?}")
        };
        // Skipped: the status example shows a fault and dropped frames, the short-circuit and the
        // failing-storage examples need other hardware.
        if ["@0007", "@000F", "@0012"]
            .iter()
            .any(|p| req.starts_with(p))
        {
            continue;
        }
        let mut reply = Vec::new();
        for &b in req.as_bytes().iter().chain(b"\r\n") {
            if let Some(r) = device.feed(b, 0) {
                reply.extend_from_slice(r);
            }
        }
        assert_eq!(
            String::from_utf8_lossy(&reply),
            format!("{rep}\r\n"),
            "reply to {req}"
        );
        checked += 1;
    }
    assert!(checked >= 14, "{checked}");
}

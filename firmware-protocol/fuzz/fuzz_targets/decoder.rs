//! Fuzz target: the frame decoder and the reference device on arbitrary bytes.
//!
//! Properties checked on every input: nothing panics; every frame the decoder yields re-encodes to
//! exactly the bytes it was decoded from (so it was a complete, CRC-valid frame in the input); every
//! reply the device emits is itself a valid reply frame.
#![no_main]

use firmware_protocol::device::{Channels, Device, DeviceConfig, NoStorage};
use firmware_protocol::frame::{Decoder, START_REPLY, START_REQUEST};
use firmware_protocol::{Fault, Reply};
use libfuzzer_sys::fuzz_target;

struct Dark;

impl Channels for Dark {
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

fuzz_target!(|data: &[u8]| {
    let mut d = Decoder::new();
    let mut start = 0;
    for (i, &b) in data.iter().enumerate() {
        if b == START_REQUEST || b == START_REPLY {
            start = i;
        }
        if let Some(Ok(f)) = d.push(b) {
            assert_eq!(f.encode().as_bytes(), &data[start..=i]);
        }
    }
    let mut device = Device::new(DeviceConfig::default(), Dark, NoStorage, 0);
    for (i, &b) in data.iter().enumerate() {
        if let Some(reply) = device.feed(b, i as u32) {
            let mut rd = Decoder::new();
            let frames: Vec<_> = reply.iter().filter_map(|&x| rd.push(x)).collect();
            assert!(
                matches!(frames.as_slice(), [Ok(f)] if Reply::from_frame(f).is_ok()),
                "bad reply {:?}",
                reply
            );
        }
    }
});

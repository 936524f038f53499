//! Test-only references shared by the imaging tests: an independent Bayer mosaicker with its own
//! table of the four patterns, seeded random images, synthetic scenes and PSNR.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::BayerPattern;

/// Channel index (0 = R, 1 = G, 2 = B) of pixel (x, y), written out from the pattern names
/// ("RGGB" = the top-left 2x2 block read row by row) without using `BayerPattern::sites`.
pub fn reference_channel(pattern: BayerPattern, x: usize, y: usize) -> usize {
    let table: [[usize; 2]; 2] = match pattern {
        BayerPattern::Rggb => [[0, 1], [1, 2]],
        BayerPattern::Grbg => [[1, 0], [2, 1]],
        BayerPattern::Gbrg => [[1, 2], [0, 1]],
        BayerPattern::Bggr => [[2, 1], [1, 0]],
    };
    table[y % 2][x % 2]
}

/// Samples packed RGB8 through the colour filter array.
pub fn mosaic(rgb: &[u8], w: usize, h: usize, pattern: BayerPattern) -> Vec<u8> {
    let mut raw = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            raw[y * w + x] = rgb[3 * (y * w + x) + reference_channel(pattern, x, y)];
        }
    }
    raw
}

/// Reflect-101 mirroring written independently of the library's.
pub fn reflect(i: isize, n: usize) -> usize {
    let n = n as isize;
    let mut i = i;
    while i < 0 || i >= n {
        i = if i < 0 { -i } else { 2 * (n - 1) - i };
    }
    i as usize
}

pub fn random_bytes(len: usize, seed: u64) -> Vec<u8> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..len).map(|_| rng.gen()).collect()
}

/// Colour blocks of `block` pixels: primaries, white, gray, black and colour-checker patches.
pub fn colour_blocks(w: usize, h: usize, block: usize) -> Vec<u8> {
    const COLOURS: [[u8; 3]; 14] = [
        [255, 0, 0],
        [0, 255, 0],
        [0, 0, 255],
        [255, 255, 255],
        [128, 128, 128],
        [0, 0, 0],
        [115, 82, 68],
        [194, 150, 130],
        [98, 122, 157],
        [87, 108, 67],
        [133, 128, 177],
        [103, 189, 170],
        [214, 126, 44],
        [80, 91, 166],
    ];
    let cols = w.div_ceil(block);
    let mut rgb = vec![0u8; 3 * w * h];
    for y in 0..h {
        for x in 0..w {
            let k = (y / block) * cols + x / block;
            rgb[3 * (y * w + x)..][..3].copy_from_slice(&COLOURS[(k * 5 + 3) % COLOURS.len()]);
        }
    }
    rgb
}

/// A gray zone plate `128 + 100 cos(pi r^2 / (2 * scale))`, whose frequency rises with the radius.
pub fn zone_plate(w: usize, h: usize, scale: f64) -> Vec<u8> {
    let mut rgb = vec![0u8; 3 * w * h];
    for y in 0..h {
        for x in 0..w {
            let (dx, dy) = (x as f64 - w as f64 / 2.0, y as f64 - h as f64 / 2.0);
            let v =
                128.0 + 100.0 * (std::f64::consts::PI * (dx * dx + dy * dy) / (2.0 * scale)).cos();
            let v = v.round() as u8;
            rgb[3 * (y * w + x)..][..3].copy_from_slice(&[v, v, v]);
        }
    }
    rgb
}

/// PSNR in dB over pixels at least `margin` away from the border.
pub fn psnr(a: &[u8], b: &[u8], w: usize, h: usize, channels: usize, margin: usize) -> f64 {
    let mut se = 0.0;
    let mut n = 0usize;
    for y in margin..h - margin {
        for x in margin..w - margin {
            for c in 0..channels {
                let i = channels * (y * w + x) + c;
                let d = a[i] as f64 - b[i] as f64;
                se += d * d;
                n += 1;
            }
        }
    }
    let mse = se / n as f64;
    10.0 * (255.0f64 * 255.0 / mse).log10()
}

/// The RGB photograph shipped with the tests (`tests/fixtures/grace_hopper.jpg`, found from the
/// crate's folder). A missing or unreadable fixture panics: a test that cannot run must not pass.
pub fn hopper() -> (Vec<u8>, usize, usize) {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/grace_hopper.jpg");
    let img = match image::open(&path) {
        Ok(img) => img.to_rgb8(),
        Err(e) => panic!(
            "test fixture {} cannot be read ({e}); see tests/fixtures/README.md",
            path.display()
        ),
    };
    let (w, h) = (img.width() as usize, img.height() as usize);
    (img.into_raw(), w, h)
}

//! Interpolation kernels shared by the imaging code, the engine and the simulator.

/// Catmull-Rom (Keys a = -0.5) weights of the four taps at -1, 0, 1, 2 for fraction `t`.
#[inline]
pub fn catmull_rom(t: f32) -> [f32; 4] {
    let t2 = t * t;
    let t3 = t2 * t;
    [
        -0.5 * t3 + t2 - 0.5 * t,
        1.5 * t3 - 2.5 * t2 + 1.0,
        -1.5 * t3 + 2.0 * t2 + 0.5 * t,
        0.5 * t3 - 0.5 * t2,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn catmull_rom_weights_partition_unity_and_interpolate() {
        for i in 0..=10 {
            let t = i as f32 / 10.0;
            let w = catmull_rom(t);
            assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-6);
            // Reproduces a linear ramp exactly: sum w_k (k - 1) = t.
            let lin: f32 = w
                .iter()
                .enumerate()
                .map(|(k, wk)| wk * (k as f32 - 1.0))
                .sum();
            assert!((lin - t).abs() < 1e-6);
        }
        assert_eq!(catmull_rom(0.0), [0.0, 1.0, 0.0, 0.0]);
    }
}

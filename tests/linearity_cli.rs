//! `brushcam calibrate linearity --mock`: the CSV (every sample, the fitted line, one fit row a
//! channel and sweep), the PNG plot (decodes, 800x500), and no overwrite without `--force`.

use std::process::Command;

fn brushcam() -> Command {
    Command::new(env!("CARGO_BIN_EXE_brushcam"))
}

#[test]
fn writes_csv_and_plot_and_refuses_to_overwrite() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("lin");
    let run = |force: bool| {
        let mut c = brushcam();
        c.args(["calibrate", "linearity", "--mock", "--output"])
            .arg(&out_dir);
        if force {
            c.arg("--force");
        }
        c.output().unwrap()
    };
    let out = run(false);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("onset (> 2 % off the line)"), "{stdout}");

    let csv = std::fs::read_to_string(out_dir.join("linearity.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("sweep,x,red,green,blue,line_red,line_green,line_blue")
    );
    let shutter_rows = csv.lines().filter(|l| l.starts_with("shutter_s,")).count();
    let light_rows = csv
        .lines()
        .filter(|l| l.starts_with("light_level,"))
        .count();
    assert!(shutter_rows >= 6, "{csv}");
    assert_eq!(light_rows, 15, "{csv}");
    // Exposures double from 50 us.
    let xs: Vec<f64> = csv
        .lines()
        .filter(|l| l.starts_with("shutter_s,"))
        .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    assert!((xs[0] - 50e-6).abs() < 1e-9, "{xs:?}");
    for w in xs.windows(2) {
        assert!((w[1] / w[0] - 2.0).abs() < 0.01, "{xs:?}");
    }
    for ch in ["red", "green", "blue"] {
        assert!(
            csv.contains(&format!("fit,shutter_s,{ch},")),
            "no {ch} fit:\n{csv}"
        );
    }
    let png = image::open(out_dir.join("linearity.png")).unwrap();
    assert_eq!((png.width(), png.height()), (800, 500));

    let again = run(false);
    assert!(!again.status.success());
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(
        stderr.contains("exists (replace it with --force"),
        "{stderr}"
    );
    assert!(run(true).status.success());
}

//! A 1 m x 1 m scan at 18 px/mm (18,000 x 18,000 px) in bounded memory: a simulated raster of
//! 1024 x 768 frames pasted onto a canvas that keeps at most `BIGSCAN_BUDGET_MIB` of tiles in
//! memory and spills the rest to a file, then exported as a streaming PNG and a tiled pyramidal
//! BigTIFF. Prints the time of each stage and the process' peak resident set (VmHWM from
//! /proc/self/status) after each; fails if the peak passes 1 GiB.
//!
//! Frames come from a procedural surface at their true poses and are pasted directly (see
//! benches/support/bigscan.rs): the tracker's memory is per frame, the canvas' grows with the scan.
//!
//! `cargo bench --bench bigscan` (release). Environment: `BIGSCAN_SIDE` (px, default 18000),
//! `BIGSCAN_BUDGET_MIB` (default 256), `BIGSCAN_DIR` (folder for the spill file and the outputs,
//! default the system temporary folder; they are removed at the end).

mod support {
    pub mod bigscan;
}

use std::time::Instant;

use brushcam::mosaic::canvas::Canvas;
use brushcam::output::{png::save_png, tiff::save_tiff};
use brushcam::session::spill::SpillFile;

const GIB: u64 = 1 << 30;

/// Peak resident set of this process so far, in bytes.
fn vm_hwm() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map_or(0, |kb| kb * 1024)
}

fn env_or(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn mib(b: u64) -> f64 {
    b as f64 / (1u64 << 20) as f64
}

fn main() -> anyhow::Result<()> {
    // `cargo bench` passes `--bench`; a filter that is not ours means another bench was asked for.
    if std::env::args()
        .skip(1)
        .any(|a| !a.starts_with('-') && a != "bigscan")
    {
        return Ok(());
    }
    let side = env_or("BIGSCAN_SIDE", 18_000) as u32;
    let budget = env_or("BIGSCAN_BUDGET_MIB", 256) << 20;
    let base = std::env::var_os("BIGSCAN_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(std::env::temp_dir);
    let dir = tempfile::tempdir_in(base)?;
    let (fw, fh) = (1024u32, 768u32);

    let mut canvas = Canvas::new(256);
    let store = SpillFile::create(dir.path(), canvas.tile_size())?;
    let max_resident = canvas.tiles_for_bytes(budget as usize);
    canvas.set_store(Box::new(store), max_resident)?;
    let poses = support::bigscan::raster(side, fw, fh);
    println!(
        "bigscan: {side}x{side} px ({:.2} m at 18 px/mm), {} frames of {fw}x{fh}, tile budget {} tiles ({:.0} MiB)",
        side as f64 / 18_000.0,
        poses.len(),
        max_resident,
        mib(budget)
    );

    let t = Instant::now();
    support::bigscan::scan(&mut canvas, &poses, fw, fh);
    let scan_s = t.elapsed().as_secs_f64();
    let hwm_scan = vm_hwm();
    let b = canvas
        .bounds()
        .ok_or_else(|| anyhow::anyhow!("nothing pasted"))?;
    println!(
        "scan: {scan_s:.1} s ({:.2} ms/frame); mosaic {}x{} px, {} tiles ({} in memory, {} spilled, {:.0} MiB of tiles in memory); peak RSS {:.0} MiB",
        scan_s * 1e3 / poses.len() as f64,
        b.width(),
        b.height(),
        canvas.tile_count(),
        canvas.resident_count(),
        canvas.spilled_count(),
        mib(canvas.memory_bytes() as u64),
        mib(hwm_scan)
    );

    let png = dir.path().join("bigscan.png");
    let t = Instant::now();
    let (w, h) = save_png(&canvas, &png, Some(18.0))?;
    let png_s = t.elapsed().as_secs_f64();
    let hwm_png = vm_hwm();
    println!(
        "png: {w}x{h} in {png_s:.1} s, {:.0} MiB; peak RSS {:.0} MiB",
        mib(std::fs::metadata(&png)?.len()),
        mib(hwm_png)
    );
    std::fs::remove_file(&png)?;

    let tif = dir.path().join("bigscan.tif");
    let t = Instant::now();
    let (w, h) = save_tiff(&canvas, &tif, Some(18.0))?;
    let tif_s = t.elapsed().as_secs_f64();
    let hwm_tif = vm_hwm();
    println!(
        "tiff: {w}x{h} pyramidal BigTIFF in {tif_s:.1} s, {:.0} MiB; peak RSS {:.0} MiB",
        mib(std::fs::metadata(&tif)?.len()),
        mib(hwm_tif)
    );
    if let Ok(keep) = std::env::var("BIGSCAN_KEEP") {
        std::fs::rename(&tif, &keep)?;
        println!("kept the BigTIFF as {keep}");
    }
    let peak = hwm_scan.max(hwm_png).max(hwm_tif);
    println!(
        "bigscan total {:.1} s; peak RSS {:.0} MiB (limit 1024 MiB)",
        scan_s + png_s + tif_s,
        mib(peak)
    );
    anyhow::ensure!(peak < GIB, "peak RSS {:.0} MiB passes 1 GiB", mib(peak));
    Ok(())
}

//! `brushcam recover SESSION`: rebuilds the mosaic of a killed scan from its last checkpoint and
//! writes it, with every journalled pose, to `SESSION/recovered/`. Best-effort: every intact tile
//! and pose is written and each damaged one named; the exit status is non-zero
//! ([`EXIT_SOMETHING_LOST`]) when anything could not be recovered.

use std::path::PathBuf;
use std::process::ExitCode;

use brushcam::session::{recover, unfinished_sessions, write_recovered};

#[derive(clap::Args)]
pub struct RecoverArgs {
    /// The scan session folder, or a folder of sessions (every unfinished one is recovered).
    #[arg(value_name = "SESSION")]
    session: PathBuf,
}

/// Exit status when the recovered files were written but something was lost.
pub const EXIT_SOMETHING_LOST: u8 = 2;

pub fn run(args: RecoverArgs) -> anyhow::Result<ExitCode> {
    super::remove_temporaries_on_signal();
    let dirs = if args.session.join(brushcam::session::INFO_FILE).is_file() {
        vec![args.session.clone()]
    } else {
        let found = unfinished_sessions(&args.session);
        if found.is_empty() {
            anyhow::bail!(
                "{}: neither a scan session nor a folder holding unfinished ones",
                args.session.display()
            );
        }
        found
    };
    let mut lost = 0usize;
    for dir in dirs {
        let r = recover(&dir)?;
        let files = write_recovered(&r)?;
        let cp = r.checkpoint.as_ref();
        println!(
            "{}: {} checkpoint {} ({} frames, {} tiles){}; {} poses journalled ({} after the checkpoint){}",
            dir.display(),
            if r.finished { "finished scan," } else { "killed scan," },
            cp.map_or(0, |c| c.generation),
            cp.map_or(0, |c| c.frames),
            r.canvas.tile_count(),
            files
                .size
                .map(|(w, h)| format!(", mosaic {w}x{h}"))
                .unwrap_or_else(|| ", nothing checkpointed yet".into()),
            r.poses.len(),
            r.frames_after_checkpoint(),
            if r.torn_tail { ", torn last row dropped" } else { "" }
        );
        if let Some(m) = &files.mosaic {
            println!("  mosaic: {}", m.display());
        }
        println!("  poses:  {}", files.poses.display());
        for d in &r.damaged {
            eprintln!("  lost: {d}");
        }
        lost += r.damaged.len();
    }
    if lost > 0 {
        eprintln!("error: {lost} damaged or missing parts could not be recovered (listed above); everything else was");
        return Ok(ExitCode::from(EXIT_SOMETHING_LOST));
    }
    Ok(ExitCode::SUCCESS)
}

//! Frames of the calibration target for the lens calibration, from the rig: on the simulated
//! scanner the mock camera is turned onto the simulated checkerboard, seen through the
//! simulator's calibration lens, and steered through the calibration poses; the frames come
//! back gray (bilinear demosaic, no flat field, no lens correction), with the truth beside them.

use std::time::Duration;

use crate::calibration::lens::Checkerboard;
use crate::calibration::FrameSource;
use crate::device::camera::mock::{fixed_lights, sim_renderer};
use crate::imaging::{DemosaicMethod, FramePipeline, LensModel};
use crate::sim::target::{calibration_lens, calibration_poses, checkerboard_surface, TargetLayout};
use crate::sim::{CameraModel, LightLevels, Renderer, SensorModel};

use super::calibration::RigCamera;
use super::rig::Rig;
use super::ScannerError;

/// Gray frames of the target and, on the simulated scanner, what the simulator knows.
pub struct TargetViews {
    pub width: u32,
    pub height: u32,
    pub frames: Vec<Vec<u8>>,
    /// The simulated lens the frames were rendered through.
    pub true_lens: Option<LensModel>,
    /// The simulated camera's px/mm.
    pub true_px_per_mm: Option<f64>,
}

/// `views` frames of `board` on the simulated scanner (an error on real devices: the operator
/// moves a real target, see `brushcam calibrate lens --frames`).
pub fn simulated_target_views(
    rig: &mut Rig,
    board: &Checkerboard,
    views: usize,
    seed: u64,
) -> Result<TargetViews, ScannerError> {
    let Some(mock) = rig.mock.clone() else {
        return Err(ScannerError::Unsupported {
            what: "simulated target views need the simulated camera (--mock)".into(),
        });
    };
    let mut model = if rig.mode.width == CameraModel::webcam().width {
        CameraModel::webcam()
    } else {
        CameraModel::fo323c()
    }
    .with_format(rig.mode.format);
    let lens = calibration_lens(&model);
    model.lens = Some(lens);
    let layout = TargetLayout {
        squares_x: board.squares_x,
        squares_y: board.squares_y,
        square_mm: board.square_mm,
    };
    let target = checkerboard_surface(&layout, model.px_per_mm, 1.0).map_err(|e| {
        ScannerError::Unsupported {
            what: format!("the simulated target: {e}"),
        }
    })?;
    let px_per_mm = model.px_per_mm;
    // The scene is swapped for the target for the views only, and put back after.
    let previous = mock.replace_renderer(sim_renderer(
        Renderer::new(target.surface.clone(), model, SensorModel::default(), seed),
        fixed_lights(LightLevels::default()),
    ));
    let home = rig.home;
    let result = capture(rig, &mock, &target, views);
    if let Some(r) = previous {
        mock.set_renderer(r);
    }
    mock.set_pose(home);
    let (frames, width, height) = result?;
    Ok(TargetViews {
        width,
        height,
        frames,
        true_lens: Some(lens.into()),
        true_px_per_mm: Some(px_per_mm),
    })
}

type Captured = (Vec<Vec<u8>>, u32, u32);

fn capture(
    rig: &mut Rig,
    mock: &crate::device::camera::MockControl,
    target: &crate::sim::target::TargetSurface,
    views: usize,
) -> Result<Captured, ScannerError> {
    let credits = RigCamera::credits_of(rig);
    let mut pipeline = FramePipeline::new(DemosaicMethod::Bilinear, None);
    let mut frames = Vec::with_capacity(views);
    let (mut width, mut height) = (rig.mode.width, rig.mode.height);
    for pose in calibration_poses(target, views) {
        mock.set_pose(pose);
        // Frames rendered before the move are still queued on a free-running camera: the
        // sequence number after the move is the first at the new pose.
        let mut cam = RigCamera::new(&mut rig.camera, credits.clone());
        let frame =
            cam.frame(Duration::from_secs(5))?
                .ok_or_else(|| ScannerError::Unsupported {
                    what: "the simulated camera sent no frame in 5 s".into(),
                })?;
        let gray = pipeline
            .process_gray(&frame)
            .map_err(|e| ScannerError::Unsupported {
                what: format!("frame {}: {e}", frame.sequence),
            })?;
        (width, height) = (gray.width, gray.height);
        frames.push(gray.gray.to_vec());
    }
    Ok((frames, width, height))
}

//! The live observation O_live: one RGB-D frame of the robot's head camera, its intrinsics and
//! the camera-to-base transform, read from a recording (`rpx-sim observe` writes one; a real
//! head camera's would carry the same topics), received live from the head camera's ROS topics
//! ([`ros`], feature `intera`), or rendered from a sim scene by the sim backend.
//!
//! The camera-to-base transform is the first `/device/pose` message whose `frame_id` is
//! `robot_base` (the pose of the camera in the robot base frame).
//!
//! ```no_run
//! let obs = rpx_executor::observation::Observation::from_recording(std::path::Path::new("obs.mcap")).unwrap();
//! let table = obs.table_plane(&Default::default()).unwrap(); // in the base frame
//! println!("{}×{} px, table normal {}", obs.intrinsics.width, obs.intrinsics.height, table.normal.into_inner());
//! ```

#[cfg(feature = "intera")]
pub mod ros;

use std::path::{Path, PathBuf};

use image::RgbImage;
use nalgebra::{Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use rpx_core::camera::CameraIntrinsics;
use rpx_core::geometry::{ransac, Plane, PlaneEstimator, Pose, RansacParams};
use rpx_core::recording::{DeviceSample, Recording};

/// Frame id of the robot base in a recording's device poses.
pub const ROBOT_BASE_FRAME: &str = "robot_base";

/// One live RGB-D frame with its calibration.
#[derive(Debug, Clone)]
pub struct Observation {
    /// Where it came from (a path or a scene name), for messages.
    pub source: String,
    pub rgb: RgbImage,
    /// Metres along the optical axis, row-major; 0 where invalid.
    pub depth_m: Vec<f32>,
    pub intrinsics: CameraIntrinsics,
    /// Camera optical frame → robot base.
    pub camera_to_base: Pose,
}

/// Why an observation cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ObservationError {
    #[error("{path}: {msg}")]
    Recording { path: PathBuf, msg: String },
    #[error("{source_name}: {msg}")]
    Invalid { source_name: String, msg: String },
    #[error("{source_name}: no table plane found in the depth image ({msg}); give the table height with --table-height")]
    NoTable { source_name: String, msg: String },
}

/// Settings of the table-plane estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct TableParams {
    /// Every n-th pixel in each direction is sampled.
    pub stride: usize,
    /// RANSAC inlier distance, metres.
    pub threshold: f64,
    /// The plane's normal must be within this angle of the base's +z, radians.
    pub max_tilt: f64,
    pub seed: u64,
}

impl Default for TableParams {
    fn default() -> Self {
        Self { stride: 8, threshold: 0.01, max_tilt: 0.35, seed: 0 }
    }
}

impl Observation {
    /// Check sizes and values.
    pub fn new(source: String, rgb: RgbImage, depth_m: Vec<f32>, intrinsics: CameraIntrinsics, camera_to_base: Pose) -> Result<Self, ObservationError> {
        let invalid = |msg: String| ObservationError::Invalid { source_name: source.clone(), msg };
        intrinsics.validate().map_err(|e| invalid(e.to_string()))?;
        if rgb.width() != intrinsics.width || rgb.height() != intrinsics.height {
            return Err(invalid(format!("colour image {}×{} but intrinsics {}×{}", rgb.width(), rgb.height(), intrinsics.width, intrinsics.height)));
        }
        if depth_m.len() != (intrinsics.width * intrinsics.height) as usize {
            return Err(invalid(format!("{} depth values for a {}×{} image", depth_m.len(), intrinsics.width, intrinsics.height)));
        }
        let t = camera_to_base.translation.vector;
        if !(t.iter().all(|v| v.is_finite()) && camera_to_base.rotation.coords.iter().all(|v| v.is_finite())) {
            return Err(invalid("camera-to-base transform is not finite".into()));
        }
        Ok(Self { source, rgb, depth_m, intrinsics, camera_to_base })
    }

    /// The first synchronised RGB-D frame of `path` and its camera-to-base device pose.
    pub fn from_recording(path: &Path) -> Result<Self, ObservationError> {
        Self::from_recording_with(path, None)
    }

    /// As [`Observation::from_recording`], with the camera-to-base transform from a calibration
    /// (`crate::calibration`) when given: then the recording need not carry one.
    pub fn from_recording_with(path: &Path, calibration: Option<Pose>) -> Result<Self, ObservationError> {
        let err = |msg: String| ObservationError::Recording { path: path.to_path_buf(), msg };
        let rec = Recording::open(path).map_err(|e| err(e.to_string()))?;
        let frame = rec
            .frames()
            .map_err(|e| err(e.to_string()))?
            .next()
            .ok_or_else(|| err("no synchronised RGB-D frame (needs colour, depth and calibration topics)".into()))?
            .map_err(|e| err(e.to_string()))?;
        let mut camera_to_base = calibration;
        for s in rec.device_streams().map_err(|e| err(e.to_string()))?.take_while(|_| camera_to_base.is_none()) {
            if let DeviceSample::Pose(p) = s.map_err(|e| err(e.to_string()))? {
                if p.frame_id == ROBOT_BASE_FRAME {
                    let [x, y, z, w] = p.pose.orientation;
                    let q = UnitQuaternion::try_new(Quaternion::new(w, x, y, z), 1e-9).ok_or_else(|| err("camera-to-base rotation is a zero quaternion".into()))?;
                    camera_to_base = Some(Pose::from_parts(Translation3::from(Vector3::from(p.pose.position)), q));
                    break;
                }
            }
        }
        let camera_to_base = camera_to_base.ok_or_else(|| err(format!("no /device/pose with frame_id {ROBOT_BASE_FRAME:?}: the camera-to-base calibration is missing (give it with --calibration FILE.toml)")))?;
        let (w, h) = (frame.color.width, frame.color.height);
        let rgb = RgbImage::from_raw(w, h, frame.color.data.clone()).ok_or_else(|| err(format!("colour buffer does not hold {w}×{h} RGB8")))?;
        let depth_m = frame.depth.to_metres();
        if frame.depth.width != w || frame.depth.height != h {
            return Err(err(format!("depth {}×{} is not registered to colour {w}×{h}", frame.depth.width, frame.depth.height)));
        }
        Self::new(path.display().to_string(), rgb, depth_m, frame.intrinsics, camera_to_base)
    }

    /// The depth points in the robot base frame, every `stride`-th pixel in each direction.
    pub fn points_in_base(&self, stride: usize) -> Vec<Point3<f64>> {
        let (w, h) = (self.intrinsics.width as usize, self.intrinsics.height as usize);
        let stride = stride.max(1);
        let mut pts = Vec::new();
        for y in (0..h).step_by(stride) {
            for x in (0..w).step_by(stride) {
                let d = self.depth_m[y * w + x];
                if d.is_finite() && d > 0.0 {
                    let [px, py, pz] = self.intrinsics.back_project(x as f64, y as f64, d as f64);
                    pts.push(self.camera_to_base * Point3::new(px, py, pz));
                }
            }
        }
        pts
    }

    /// The table top in the robot base frame, normal up: a RANSAC plane through the depth
    /// points whose normal is within `max_tilt` of the base's +z.
    pub fn table_plane(&self, params: &TableParams) -> Result<Plane, ObservationError> {
        let no = |msg: String| ObservationError::NoTable { source_name: self.source.clone(), msg };
        let pts = self.points_in_base(params.stride);
        // Only near-horizontal planes count: drop points whose local normal is unknown by
        // fitting repeatedly and rejecting tilted consensus sets.
        let mut remaining = pts;
        for _ in 0..3 {
            let rp = RansacParams { threshold: params.threshold, max_iterations: 500, confidence: 0.999, min_inliers: 50, seed: params.seed };
            let c = ransac(&PlaneEstimator, &remaining, &rp).map_err(|e| no(e.to_string()))?;
            let up = if c.model.normal.z < 0.0 { Plane { normal: -c.model.normal, offset: -c.model.offset } } else { c.model };
            if up.normal.z >= params.max_tilt.cos() {
                return Ok(up);
            }
            let inl: std::collections::HashSet<usize> = c.inliers.into_iter().collect();
            remaining = remaining.into_iter().enumerate().filter(|(i, _)| !inl.contains(i)).map(|(_, p)| p).collect();
        }
        Err(no(format!("the dominant planes are tilted more than {:.0}° from horizontal", params.max_tilt.to_degrees())))
    }
}

/// The table in a camera frame from 3D points of that camera's image (e.g. a clip's first-frame
/// patch points): the largest RANSAC plane (inlier distance `threshold`) whose normal is within
/// `max_tilt` of the camera's up (−y, image rows grow downwards), oriented towards the camera
/// (the camera is above the table). Tries the three largest planes; `None` when none qualifies.
///
/// ```
/// use nalgebra::Point3;
/// use rpx_executor::observation::table_in_camera;
/// // A floor 1 m below a level camera: normal (0, −1, 0), the camera 1 m above it.
/// let pts: Vec<Point3<f64>> = (0..400).map(|i| Point3::new((i % 20) as f64 * 0.05 - 0.5, 1.0, 1.0 + (i / 20) as f64 * 0.05)).collect();
/// let p = table_in_camera(&pts, 0.01, 1.0).unwrap();
/// assert!((p.normal.y + 1.0).abs() < 1e-6 && (p.signed_distance(&Point3::origin()) - 1.0).abs() < 1e-6);
/// ```
pub fn table_in_camera(points: &[Point3<f64>], threshold: f64, max_tilt: f64) -> Option<Plane> {
    let mut remaining = points.to_vec();
    for _ in 0..3 {
        let rp = RansacParams { threshold, max_iterations: 400, confidence: 0.999, min_inliers: 12, seed: 0 };
        let c = ransac(&PlaneEstimator, &remaining, &rp).ok()?;
        let towards = if c.model.signed_distance(&Point3::origin()) < 0.0 { Plane { normal: -c.model.normal, offset: -c.model.offset } } else { c.model };
        if -towards.normal.y >= max_tilt.cos() {
            return Some(towards);
        }
        let inl: std::collections::HashSet<usize> = c.inliers.into_iter().collect();
        remaining = remaining.into_iter().enumerate().filter(|(i, _)| !inl.contains(i)).map(|(_, p)| p).collect();
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_plane_of_a_synthetic_view() {
        // A camera 1 m above a table at z = -0.1 looking straight down (optical z = base −z).
        let k = CameraIntrinsics::pinhole(64, 48, 50.0, 50.0, 31.5, 23.5);
        let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let cam = Pose::from_parts(Translation3::new(0.5, 0.0, 0.9), down);
        let depth = vec![1.0f32; 64 * 48];
        let obs = Observation::new("synthetic".into(), RgbImage::new(64, 48), depth, k, cam).unwrap();
        let p = obs.table_plane(&TableParams { stride: 2, ..Default::default() }).unwrap();
        assert!(p.normal.z > 0.999, "{:?}", p.normal);
        assert!((p.signed_distance(&Point3::new(0.3, 0.2, -0.1))).abs() < 1e-6);
        let bad = Observation::new("synthetic".into(), RgbImage::new(64, 48), vec![0.0; 10], k, cam).unwrap_err();
        assert!(bad.to_string().contains("10 depth values"), "{bad}");
        let empty = Observation::new("empty".into(), RgbImage::new(64, 48), vec![0.0; 64 * 48], k, cam).unwrap();
        assert!(empty.table_plane(&Default::default()).unwrap_err().to_string().contains("--table-height"));
    }
}

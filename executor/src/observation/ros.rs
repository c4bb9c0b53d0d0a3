//! The live observation from the robot's head camera over ROS 1 (feature `intera`):
//! [`Observation::from_ros`] subscribes to a colour `sensor_msgs/Image` (rgb8 or bgr8), a depth
//! `sensor_msgs/Image` registered to it (16UC1 millimetres or 32FC1 metres; 0, NaN and ∞ are
//! invalid) and the colour camera's `sensor_msgs/CameraInfo` (K and D → intrinsics), pairs
//! colour and depth by nearest header stamp (at most [`RosCameraOptions::max_skew`] apart) and
//! converts them (`rpx_robot::intera::camera` does the ROS side).
//!
//! The ROS topics carry no camera-to-base transform: it comes from a calibration file
//! (`rpx-exec --calibration FILE.toml`, see [`crate::calibration`]).
//!
//! ```no_run
//! use rpx_executor::observation::{Observation, ros::RosCameraOptions};
//! let cam = rpx_executor::calibration::load_camera_to_base(std::path::Path::new("calib.toml")).unwrap();
//! let obs = Observation::from_ros("http://localhost:11311", &RosCameraOptions::default(), Some(cam)).unwrap();
//! println!("{}×{}", obs.intrinsics.width, obs.intrinsics.height);
//! ```

use std::time::Duration;

use image::RgbImage;
use rpx_core::camera::{CameraIntrinsics, Distortion};
use rpx_core::geometry::Pose;
pub use rpx_robot::intera::camera::CameraTopics;
use rpx_robot::intera::camera::{receive, CameraMessages};
use rpx_robot::intera::ros::Image;

use super::{Observation, ObservationError};

/// Topics and waits of [`Observation::from_ros`].
#[derive(Debug, Clone, PartialEq)]
pub struct RosCameraOptions {
    pub topics: CameraTopics,
    /// Largest colour–depth stamp difference of a pair.
    pub max_skew: Duration,
    /// How long to wait for the three topics.
    pub timeout: Duration,
    pub node_name: String,
}

impl Default for RosCameraOptions {
    fn default() -> Self {
        Self { topics: CameraTopics::default(), max_skew: Duration::from_millis(50), timeout: Duration::from_secs(5), node_name: "rpx_exec_camera".into() }
    }
}

/// The rows of `img`, `bpp` bytes a pixel, checked against `step` and the buffer.
fn rows<'a>(img: &'a Image, bpp: usize, topic: &str) -> Result<Vec<&'a [u8]>, String> {
    let (w, h, step) = (img.width as usize, img.height as usize, img.step as usize);
    if step < w * bpp || img.data.len() < step * h {
        return Err(format!("{topic}: {} image {w}×{h} with step {step} has {} bytes, too few", img.encoding, img.data.len()));
    }
    Ok((0..h).map(|y| &img.data[y * step..y * step + w * bpp]).collect())
}

/// An rgb8/bgr8 image as RGB.
pub fn color_from_ros(img: &Image, topic: &str) -> Result<RgbImage, String> {
    let bgr = match img.encoding.as_str() {
        "rgb8" => false,
        "bgr8" => true,
        other => return Err(format!("{topic}: colour encoding {other:?} is not supported (use rgb8 or bgr8)")),
    };
    let mut data = Vec::with_capacity(img.width as usize * img.height as usize * 3);
    for row in rows(img, 3, topic)? {
        for px in row.chunks_exact(3) {
            data.extend_from_slice(&if bgr { [px[2], px[1], px[0]] } else { [px[0], px[1], px[2]] });
        }
    }
    RgbImage::from_raw(img.width, img.height, data).ok_or_else(|| format!("{topic}: colour buffer does not hold {}×{} RGB8", img.width, img.height))
}

/// A 16UC1 (mm) or 32FC1 (m) image as metres, 0 where invalid.
pub fn depth_from_ros(img: &Image, topic: &str) -> Result<Vec<f32>, String> {
    let big = img.is_bigendian != 0;
    let (bpp, mm) = match img.encoding.as_str() {
        "16UC1" | "mono16" => (2, true),
        "32FC1" => (4, false),
        other => return Err(format!("{topic}: depth encoding {other:?} is not supported (use 16UC1 millimetres or 32FC1 metres)")),
    };
    let mut out = Vec::with_capacity(img.width as usize * img.height as usize);
    for row in rows(img, bpp, topic)? {
        for px in row.chunks_exact(bpp) {
            let m = if mm {
                let v = if big { u16::from_be_bytes([px[0], px[1]]) } else { u16::from_le_bytes([px[0], px[1]]) };
                rpx_core::camera::depth_mm_to_m(v)
            } else {
                let b = [px[0], px[1], px[2], px[3]];
                let v = if big { f32::from_be_bytes(b) } else { f32::from_le_bytes(b) };
                if v.is_finite() && v > 0.0 { v } else { 0.0 }
            };
            out.push(m);
        }
    }
    Ok(out)
}

/// Check and convert one received colour/depth pair and CameraInfo.
pub fn observation_from_messages(m: &CameraMessages, topics: &CameraTopics, camera_to_base: Pose, source: String) -> Result<Observation, ObservationError> {
    let invalid = |msg: String| ObservationError::Invalid { source_name: source.clone(), msg };
    let rgb = color_from_ros(&m.color, &topics.color).map_err(invalid)?;
    let depth_m = depth_from_ros(&m.depth, &topics.depth).map_err(invalid)?;
    let (w, h) = (m.color.width, m.color.height);
    if (m.depth.width, m.depth.height) != (w, h) {
        return Err(invalid(format!("depth {}×{} on {} is not registered to colour {w}×{h} on {}", m.depth.width, m.depth.height, topics.depth, topics.color)));
    }
    if (m.info.width, m.info.height) != (w, h) {
        return Err(invalid(format!("CameraInfo on {} is for {}×{} but the images are {w}×{h}", topics.info, m.info.width, m.info.height)));
    }
    let distortion = if m.info.D.iter().all(|&d| d == 0.0) { Distortion::None } else { Distortion::from_model(&m.info.distortion_model, &m.info.D).map_err(|e| invalid(format!("{}: {e}", topics.info)))? };
    let intrinsics = CameraIntrinsics::from_k(w, h, &m.info.K, distortion).map_err(|e| invalid(format!("{}: {e}", topics.info)))?;
    Observation::new(source, rgb, depth_m, intrinsics, camera_to_base)
}

impl Observation {
    /// One RGB-D frame from the head camera's ROS topics at `master_uri` (see the module docs);
    /// `camera_to_base` from the calibration file, required (ROS carries none).
    pub fn from_ros(master_uri: &str, opts: &RosCameraOptions, camera_to_base: Option<Pose>) -> Result<Self, ObservationError> {
        let source = format!("ROS camera at {master_uri}");
        let camera_to_base = camera_to_base.ok_or_else(|| ObservationError::Invalid {
            source_name: source.clone(),
            msg: "the ROS camera topics carry no camera-to-base transform; give it with --calibration FILE.toml".into(),
        })?;
        let m = receive(master_uri, &opts.node_name, &opts.topics, opts.max_skew, opts.timeout).map_err(|e| ObservationError::Invalid { source_name: source.clone(), msg: e.to_string() })?;
        observation_from_messages(&m, &opts.topics, camera_to_base, source)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encodings_convert_and_unknown_ones_are_named() {
        let mut c = Image { width: 2, height: 1, step: 8, encoding: "bgr8".into(), data: vec![1, 2, 3, 4, 5, 6, 0, 0], ..Default::default() };
        assert_eq!(color_from_ros(&c, "/c").unwrap().into_raw(), vec![3, 2, 1, 6, 5, 4]);
        c.encoding = "rgba8".into();
        let e = color_from_ros(&c, "/c").unwrap_err();
        assert!(e.contains("rgba8") && e.contains("/c"), "{e}");
        let d = Image { width: 2, height: 1, step: 4, encoding: "16UC1".into(), data: [1500u16, 0].iter().flat_map(|v| v.to_le_bytes()).collect(), ..Default::default() };
        let m = depth_from_ros(&d, "/d").unwrap();
        assert!((m[0] - 1.5).abs() < 1e-6 && m[1] == 0.0, "{m:?}");
        let f = Image { width: 2, height: 1, step: 8, encoding: "32FC1".into(), data: [0.75f32, f32::NAN].iter().flat_map(|v| v.to_le_bytes()).collect(), ..Default::default() };
        assert_eq!(depth_from_ros(&f, "/d").unwrap(), vec![0.75, 0.0]);
        let e = depth_from_ros(&Image { encoding: "8UC1".into(), ..d }, "/d").unwrap_err();
        assert!(e.contains("8UC1") && e.contains("/d"), "{e}");
    }
}

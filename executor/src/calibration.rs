//! The head camera's extrinsic calibration (camera optical frame → robot base) from a TOML file,
//! for live observations whose recording does not carry it (a real head camera's topics), or to
//! override the one it carries (`rpx-exec --calibration FILE`).
//!
//! Format (metres; unit quaternion in x, y, z, w order as ROS writes it; the optical frame is
//! x right, y down, z forward):
//!
//! ```toml
//! # camera_to_base.toml: pose of the head camera's optical frame in the Sawyer's base frame
//! [camera_to_base]
//! translation = [0.25, 0.0, 0.80]
//! rotation_xyzw = [0.66, -0.66, 0.25, -0.25]
//! ```
//!
//! A hand-eye calibration (e.g. ROS `easy_handeye` with a marker in the gripper) gives these
//! numbers; `tf_echo base head_camera_optical` prints them in this order.
//!
//! ```
//! let pose = rpx_executor::calibration::parse_camera_to_base(
//!     "[camera_to_base]\ntranslation = [0.25, 0.0, 0.8]\nrotation_xyzw = [0.0, 0.0, 0.0, 1.0]\n",
//!     "inline",
//! ).unwrap();
//! assert_eq!(pose.translation.vector.z, 0.8);
//! ```

use std::path::Path;

use nalgebra::{Quaternion, Translation3, UnitQuaternion, Vector3};
use rpx_core::geometry::Pose;
use serde::Deserialize;

/// Why a calibration file cannot be used.
#[derive(Debug, thiserror::Error)]
#[error("calibration {source_name}: {msg}")]
pub struct CalibrationError {
    pub source_name: String,
    pub msg: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    camera_to_base: Extrinsics,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Extrinsics {
    translation: [f64; 3],
    rotation_xyzw: [f64; 4],
}

/// Parse the TOML text of a calibration file; `source_name` names it in errors.
pub fn parse_camera_to_base(text: &str, source_name: &str) -> Result<Pose, CalibrationError> {
    let err = |msg: String| CalibrationError { source_name: source_name.to_string(), msg };
    let f: File = toml::from_str(text).map_err(|e| err(format!("{e}expected [camera_to_base] with translation = [x, y, z] (m) and rotation_xyzw = [x, y, z, w]")))?;
    let e = f.camera_to_base;
    if e.translation.iter().chain(&e.rotation_xyzw).any(|v| !v.is_finite()) {
        return Err(err("a value is not a finite number".into()));
    }
    let [x, y, z, w] = e.rotation_xyzw;
    let norm = (x * x + y * y + z * z + w * w).sqrt();
    // A hand-copied quaternion is often rounded; one far from unit length is a mistake.
    if (norm - 1.0).abs() > 0.01 {
        return Err(err(format!("rotation_xyzw has length {norm:.4}, not 1: is it a unit quaternion in x, y, z, w order?")));
    }
    let q = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
    Ok(Pose::from_parts(Translation3::from(Vector3::from(e.translation)), q))
}

/// Read a calibration file.
pub fn load_camera_to_base(path: &Path) -> Result<Pose, CalibrationError> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| CalibrationError { source_name: name.clone(), msg: e.to_string() })?;
    parse_camera_to_base(&text, &name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_rejects_with_the_reason() {
        let p = parse_camera_to_base("[camera_to_base]\ntranslation = [1.0, 2.0, 3.0]\nrotation_xyzw = [0.0, 0.0, 0.7071068, 0.7071068]\n", "a.toml").unwrap();
        // 90° about z: the camera's x axis is the base's y axis.
        let x = p.rotation * Vector3::x();
        assert!((x - Vector3::y()).norm() < 1e-6, "{x}");
        assert_eq!(p.translation.vector, Vector3::new(1.0, 2.0, 3.0));
        let e = parse_camera_to_base("[camera_to_base]\ntranslation = [1.0, 2.0, 3.0]\nrotation_xyzw = [0.0, 0.0, 0.0, 2.0]\n", "b.toml").unwrap_err().to_string();
        assert!(e.contains("b.toml") && e.contains("not 1"), "{e}");
        let e = parse_camera_to_base("[camera_to_base]\ntranslation = [1.0, 2.0]\n", "c.toml").unwrap_err().to_string();
        assert!(e.contains("c.toml") && e.contains("rotation_xyzw"), "{e}");
        assert!(load_camera_to_base(Path::new("/nonexistent/calib.toml")).unwrap_err().to_string().contains("/nonexistent/calib.toml"));
    }
}

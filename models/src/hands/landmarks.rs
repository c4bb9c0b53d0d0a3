//! The 21-landmark model on a hand ROI, as MediaPipe's `HandLandmarkCpu` graph runs it: warp the
//! rotated ROI to 224×224 (bilinear, edge pixels replicated), run the model, and map its outputs
//! back: image landmarks through the ROI (x, y in frame pixels; z on the same pixel scale as x,
//! relative to the wrist: `z / 224 / 0.4 × ROI side`), world landmarks (metres, centred on the
//! hand) rotated by the ROI's rotation, the hand-presence score and the handedness.
//!
//! ```no_run
//! use rpx_models::hands::{HandLandmarker, RgbImageView, RotatedRect};
//! use rpx_models::registry::Registry;
//! let landmarker = HandLandmarker::from_registry(&Registry::from_env()?)?;
//! let pixels = vec![0u8; 640 * 480 * 3];
//! let frame = RgbImageView::new(640, 480, &pixels)?;
//! let roi = RotatedRect::new([320.0, 240.0], [300.0, 300.0], 0.0);
//! let hand = landmarker.run(frame, &roi)?;
//! println!("presence {:.2}, index tip at {:?}", hand.presence, hand.image_landmarks[8]);
//! # Ok::<(), rpx_models::hands::HandsError>(())
//! ```

use rpx_core::hand::{Handedness, NUM_JOINTS};

use super::image::{warp_to_tensor, Border, RgbImageView, RotatedRect, TensorLayout};
use super::HandsError;
use crate::onnx::{F32Tensor, OnnxModel};
use crate::registry::{Registry, Role};

/// `normalize_z` of MediaPipe's `TensorsToLandmarksCalculator` for the hand model.
const NORMALIZE_Z: f32 = 0.4;

/// What the landmark model says about one ROI.
#[derive(Debug, Clone, PartialEq)]
pub struct LandmarkResult {
    /// Frame pixels; z relative to the wrist, on the x scale (negative = towards the camera).
    pub image_landmarks: [[f32; 3]; NUM_JOINTS],
    /// Metres, origin near the hand's centre, axes of the frame (x right, y down, z away).
    pub world_landmarks: [[f32; 3]; NUM_JOINTS],
    /// Hand presence in `[0, 1]` (`hand_flag`).
    pub presence: f32,
    /// MediaPipe's label.
    pub handedness: Handedness,
    /// The probability of that label.
    pub handedness_score: f32,
}

/// The hand landmark model.
#[derive(Debug, Clone)]
pub struct HandLandmarker {
    model: OnnxModel,
    layout: TensorLayout,
    input_size: usize,
}

impl HandLandmarker {
    /// The registry's first `hand_landmark` model (MediaPipe hand_landmark_full, model
    /// complexity 1, as written by `make setup`).
    pub fn from_registry(registry: &Registry) -> Result<Self, HandsError> {
        Self::from_registry_named(registry, None)
    }

    /// A named `hand_landmark` model, e.g. `mediapipe_hand_landmark_lite`.
    pub fn from_registry_named(registry: &Registry, name: Option<&str>) -> Result<Self, HandsError> {
        let entry = registry.get(Role::HandLandmark, name)?;
        let layout = entry.inputs.first().and_then(|t| TensorLayout::from_shape(&t.shape)).unwrap_or(TensorLayout::Nchw);
        let size = 224;
        let model = OnnxModel::from_entry(entry, &[&layout.shape(size, size)], None)?;
        Self::new(model, layout, size)
    }

    /// Wraps a loaded model; its outputs must be named `landmarks`, `hand_flag`, `handedness`
    /// and `world_landmarks`.
    pub fn new(model: OnnxModel, layout: TensorLayout, input_size: usize) -> Result<Self, HandsError> {
        for name in ["landmarks", "hand_flag", "handedness", "world_landmarks"] {
            if !model.output_names().iter().any(|n| n == name) {
                return Err(HandsError::MissingOutput {
                    model: model.path().display().to_string(),
                    name,
                    available: model.output_names().join(", "),
                });
            }
        }
        Ok(HandLandmarker { model, layout, input_size })
    }

    /// The model input for `roi` (exposed for tests and for batching elsewhere).
    pub fn input_tensor(&self, frame: RgbImageView<'_>, roi: &RotatedRect) -> Result<F32Tensor, HandsError> {
        let n = self.input_size;
        let mut input = vec![0f32; n * n * 3];
        warp_to_tensor(frame, roi, n, n, self.layout, Border::Replicate, &mut input);
        Ok(F32Tensor::new(self.layout.shape(n, n), input)?)
    }

    /// Landmarks for the hand in `roi` (a square ROI in pixels, as [`super::roi`] computes).
    pub fn run(&self, frame: RgbImageView<'_>, roi: &RotatedRect) -> Result<LandmarkResult, HandsError> {
        let outputs = self.model.run(&[self.input_tensor(frame, roi)?])?;
        let get = |name: &'static str, len: usize| -> Result<&[f32], HandsError> {
            let t = outputs.get(name).ok_or_else(|| HandsError::MissingOutput {
                model: self.model.path().display().to_string(),
                name,
                available: self.model.output_names().join(", "),
            })?;
            if t.data().len() != len {
                return Err(HandsError::OutputShape {
                    model: self.model.path().display().to_string(),
                    name,
                    expected: format!("{len} values"),
                    got: format!("{:?}", t.shape()),
                });
            }
            Ok(t.data())
        };
        let raw = get("landmarks", 3 * NUM_JOINTS)?;
        let world = get("world_landmarks", 3 * NUM_JOINTS)?;
        let presence = get("hand_flag", 1)?[0];
        let left = get("handedness", 1)?[0];
        Ok(decode(raw, world, presence, left, roi, self.input_size as f32))
    }
}

/// Maps raw model outputs back to the frame (`TensorsToLandmarks` + `LandmarkProjection` +
/// `WorldLandmarkProjection`). `left` is the model's handedness output: MediaPipe's binary
/// classification reads it as the score of the first label of `handedness.txt`, "Left".
pub(crate) fn decode(raw: &[f32], world: &[f32], presence: f32, left: f32, roi: &RotatedRect, input: f32) -> LandmarkResult {
    let mut image_landmarks = [[0f32; 3]; NUM_JOINTS];
    let mut world_landmarks = [[0f32; 3]; NUM_JOINTS];
    let (s, c) = roi.rotation.sin_cos();
    for j in 0..NUM_JOINTS {
        let [x, y] = roi.to_frame([raw[3 * j] / input, raw[3 * j + 1] / input]);
        let z = raw[3 * j + 2] / input / NORMALIZE_Z * roi.size[0];
        image_landmarks[j] = [x, y, z];
        let (wx, wy) = (world[3 * j], world[3 * j + 1]);
        world_landmarks[j] = [c * wx - s * wy, s * wx + c * wy, world[3 * j + 2]];
    }
    let (handedness, handedness_score) = if left >= 0.5 { (Handedness::Left, left) } else { (Handedness::Right, 1.0 - left) };
    LandmarkResult { image_landmarks, world_landmarks, presence, handedness, handedness_score }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decode_maps_through_the_roi() {
        let mut raw = vec![0f32; 63];
        let mut world = vec![0f32; 63];
        // Joint 0 at the crop centre, joint 8 at the crop's top-centre, z = −22.4 (tensor px).
        raw[0..3].copy_from_slice(&[112.0, 112.0, 0.0]);
        raw[24..27].copy_from_slice(&[112.0, 0.0, -22.4]);
        world[24..27].copy_from_slice(&[0.0, -0.05, 0.01]);
        // Rotated +90°: the crop's "up" is the frame's +x.
        let roi = RotatedRect::new([300.0, 200.0], [100.0, 100.0], std::f32::consts::FRAC_PI_2);
        let r = decode(&raw, &world, 0.97, 0.2, &roi, 224.0);
        assert!((r.image_landmarks[0][0] - 300.0).abs() < 1e-4 && (r.image_landmarks[0][1] - 200.0).abs() < 1e-4);
        let tip = r.image_landmarks[8];
        assert!((tip[0] - 350.0).abs() < 1e-4 && (tip[1] - 200.0).abs() < 1e-4, "{tip:?}");
        assert!((tip[2] - (-22.4 / 224.0 / 0.4 * 100.0)).abs() < 1e-4);
        let w = r.world_landmarks[8];
        assert!((w[0] - 0.05).abs() < 1e-6 && w[1].abs() < 1e-6 && w[2] == 0.01, "{w:?}");
        assert_eq!(r.handedness, Handedness::Right);
        assert!((r.handedness_score - 0.8).abs() < 1e-6);
        assert_eq!(decode(&raw, &world, 0.97, 0.7, &roi, 224.0).handedness, Handedness::Left);
    }
}

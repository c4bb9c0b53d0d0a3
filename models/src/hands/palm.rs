//! Palm detection as MediaPipe's `PalmDetectionCpu` graph does it: letterbox the frame into the
//! 192×192 input (aspect kept, black padding), run the SSD detector, decode each anchor's box and
//! 7 keypoints (offsets scaled by 192), score = sigmoid of the logit clipped to ±100, keep scores
//! ≥ 0.5, weighted non-maximum suppression (IoU > 0.3 blends), then undo the letterbox.
//!
//! Keypoints, in MediaPipe's order: 0 wrist centre, 1 index MCP, 2 middle MCP, 3 ring MCP,
//! 4 pinky MCP, 5 thumb CMC, 6 thumb MCP.
//!
//! ```no_run
//! use rpx_models::hands::{PalmDetector, RgbImageView};
//! use rpx_models::registry::Registry;
//! let detector = PalmDetector::from_registry(&Registry::from_env()?)?;
//! let pixels = vec![0u8; 640 * 480 * 3];
//! let palms = detector.detect(RgbImageView::new(640, 480, &pixels)?)?;
//! for palm in &palms {
//!     println!("palm {:.2} at {:?}, hand ROI {:?}", palm.score, palm.keypoints[0], palm.hand_roi());
//! }
//! # Ok::<(), rpx_models::hands::HandsError>(())
//! ```

use super::anchors::{ssd_anchors, Anchor, SsdAnchorOptions};
use super::image::{iou, warp_to_tensor, Border, RgbImageView, RotatedRect, TensorLayout};
use super::roi::{detection_rotation, transform_rect, RectTransform};
use super::HandsError;
use crate::onnx::{F32Tensor, OnnxModel};
use crate::registry::{Registry, Role};

/// Keypoints per palm.
pub const PALM_KEYPOINTS: usize = 7;

/// One palm in frame pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct PalmDetection {
    /// Sigmoid score of the best anchor of the cluster.
    pub score: f32,
    /// `[xmin, ymin, width, height]` in pixels.
    pub bbox: [f32; 4],
    /// The 7 palm keypoints in pixels (see the module docs for their order).
    pub keypoints: [[f32; 2]; PALM_KEYPOINTS],
}

impl PalmDetection {
    /// The hand ROI MediaPipe derives from a palm (`PalmDetectionDetectionToRoi`): the box rotated
    /// so that wrist → middle MCP points up, shifted half a box towards the fingers, squared on
    /// its long side and scaled by 2.6.
    pub fn hand_roi(&self) -> RotatedRect {
        let [x, y, w, h] = self.bbox;
        let rotation = detection_rotation(self.keypoints[0], self.keypoints[2]);
        let raw = RotatedRect::new([x + w / 2.0, y + h / 2.0], [w, h], rotation);
        transform_rect(&raw, &RectTransform::PALM_TO_HAND)
    }
}

/// Decoding and suppression parameters (`TensorsToDetectionsCalculator` and
/// `NonMaxSuppressionCalculator` options of the palm graph).
#[derive(Debug, Clone, PartialEq)]
pub struct PalmDecodeOptions {
    /// Offsets are in input pixels: divide by the input size.
    pub scale: [f32; 4],
    /// Logits are clipped to ±this before the sigmoid.
    pub score_clipping: f32,
    /// Minimum sigmoid score (MediaPipe Hands' `min_detection_confidence`).
    pub min_score: f32,
    /// Boxes overlapping the cluster's best box by more than this IoU are blended into it.
    pub min_suppression_iou: f32,
}

impl Default for PalmDecodeOptions {
    fn default() -> Self {
        PalmDecodeOptions { scale: [192.0; 4], score_clipping: 100.0, min_score: 0.5, min_suppression_iou: 0.3 }
    }
}

/// A decoded box in normalised tensor coordinates, before suppression.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct RawPalm {
    score: f32,
    /// `[xmin, ymin, xmax, ymax]`.
    bbox: [f32; 4],
    keypoints: [[f32; 2]; PALM_KEYPOINTS],
}

/// Decodes every anchor whose score passes, in the detector's 18-value layout
/// (`x, y, w, h`, then 7 × `x, y`, as offsets from the anchor centre).
pub(crate) fn decode(regressors: &[f32], logits: &[f32], anchors: &[Anchor], o: &PalmDecodeOptions) -> Vec<RawPalm> {
    const COORDS: usize = 4 + 2 * PALM_KEYPOINTS;
    let mut out = Vec::new();
    for (i, anchor) in anchors.iter().enumerate() {
        let (Some(&logit), Some(r)) = (logits.get(i), regressors.get(i * COORDS..(i + 1) * COORDS)) else { break };
        let score = 1.0 / (1.0 + (-logit.clamp(-o.score_clipping, o.score_clipping)).exp());
        if score < o.min_score {
            continue;
        }
        let xc = r[0] / o.scale[0] * anchor.width + anchor.x_center;
        let yc = r[1] / o.scale[1] * anchor.height + anchor.y_center;
        let w = r[2] / o.scale[2] * anchor.width;
        let h = r[3] / o.scale[3] * anchor.height;
        if !(w > 0.0 && h > 0.0) {
            continue;
        }
        let mut keypoints = [[0f32; 2]; PALM_KEYPOINTS];
        for (k, kp) in keypoints.iter_mut().enumerate() {
            kp[0] = r[4 + 2 * k] / o.scale[0] * anchor.width + anchor.x_center;
            kp[1] = r[5 + 2 * k] / o.scale[1] * anchor.height + anchor.y_center;
        }
        out.push(RawPalm { score, bbox: [xc - w / 2.0, yc - h / 2.0, xc + w / 2.0, yc + h / 2.0], keypoints });
    }
    out
}

/// MediaPipe's weighted NMS: take the best remaining box, blend every box overlapping it by more
/// than `min_iou` (itself included) weighted by score, keep the best score, repeat on the rest.
pub(crate) fn weighted_nms(mut palms: Vec<RawPalm>, min_iou: f32) -> Vec<RawPalm> {
    palms.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut out = Vec::new();
    while let Some(best) = palms.first().cloned() {
        let (cluster, rest): (Vec<RawPalm>, Vec<RawPalm>) =
            palms.into_iter().partition(|p| iou(p.bbox, best.bbox) > min_iou);
        let total: f32 = cluster.iter().map(|p| p.score).sum();
        if cluster.is_empty() {
            // A box with a NaN coordinate overlaps nothing, not even itself: keep it as it is
            // (it is first in `rest`, which keeps the sorted order).
            palms = rest.into_iter().skip(1).collect();
            out.push(best);
            continue;
        }
        if total <= 0.0 {
            palms = rest;
            out.push(best);
            continue;
        }
        let mut blended = RawPalm { score: best.score, bbox: [0.0; 4], keypoints: [[0.0; 2]; PALM_KEYPOINTS] };
        for p in &cluster {
            for (b, v) in blended.bbox.iter_mut().zip(p.bbox) {
                *b += v * p.score;
            }
            for (bk, pk) in blended.keypoints.iter_mut().zip(p.keypoints) {
                bk[0] += pk[0] * p.score;
                bk[1] += pk[1] * p.score;
            }
        }
        blended.bbox.iter_mut().for_each(|b| *b /= total);
        blended.keypoints.iter_mut().for_each(|k| {
            k[0] /= total;
            k[1] /= total;
        });
        out.push(blended);
        palms = rest;
    }
    out
}

/// The palm detector model plus its anchors and decoding options.
#[derive(Debug, Clone)]
pub struct PalmDetector {
    model: OnnxModel,
    layout: TensorLayout,
    input_size: usize,
    anchors: Vec<Anchor>,
    options: PalmDecodeOptions,
}

impl PalmDetector {
    /// The registry's `palm_detector` model (MediaPipe palm_detection_full by default).
    pub fn from_registry(registry: &Registry) -> Result<Self, HandsError> {
        let entry = registry.get(Role::PalmDetector, None)?;
        let layout = entry.inputs.first().and_then(|t| TensorLayout::from_shape(&t.shape)).unwrap_or(TensorLayout::Nhwc);
        let size = 192;
        let model = OnnxModel::from_entry(entry, &[&layout.shape(size, size)], None)?;
        Self::new(model, layout, size, PalmDecodeOptions::default())
    }

    /// Wraps a loaded model; its outputs must be named `regressors` and `classificators`.
    pub fn new(model: OnnxModel, layout: TensorLayout, input_size: usize, options: PalmDecodeOptions) -> Result<Self, HandsError> {
        for name in ["regressors", "classificators"] {
            if !model.output_names().iter().any(|n| n == name) {
                return Err(HandsError::MissingOutput {
                    model: model.path().display().to_string(),
                    name,
                    available: model.output_names().join(", "),
                });
            }
        }
        let mut anchor_options = SsdAnchorOptions::palm_detection_full();
        anchor_options.input_width = input_size;
        anchor_options.input_height = input_size;
        let mut options = options;
        options.scale = [input_size as f32; 4];
        Ok(PalmDetector {
            model,
            layout,
            input_size,
            anchors: ssd_anchors(&anchor_options),
            options,
        })
    }

    pub fn options(&self) -> &PalmDecodeOptions {
        &self.options
    }

    /// Sets the minimum palm score (MediaPipe Hands' `min_detection_confidence`).
    pub fn set_min_score(&mut self, min_score: f32) {
        self.options.min_score = min_score;
    }

    /// All palms in the frame, best first, in frame pixels.
    pub fn detect(&self, frame: RgbImageView<'_>) -> Result<Vec<PalmDetection>, HandsError> {
        let n = self.input_size;
        // Letterbox: the square around the frame's long side, centred (`keep_aspect_ratio`).
        let side = frame.width().max(frame.height()) as f32;
        let letterbox = RotatedRect::new([frame.width() as f32 / 2.0, frame.height() as f32 / 2.0], [side, side], 0.0);
        let mut input = vec![0f32; n * n * 3];
        warp_to_tensor(frame, &letterbox, n, n, self.layout, Border::Zero, &mut input);
        let tensor = F32Tensor::new(self.layout.shape(n, n), input)?;
        let outputs = self.model.run(&[tensor])?;
        let get = |name: &'static str| {
            outputs.get(name).ok_or_else(|| HandsError::MissingOutput {
                model: self.model.path().display().to_string(),
                name,
                available: self.model.output_names().join(", "),
            })
        };
        let (regressors, logits) = (get("regressors")?, get("classificators")?);
        let expected = self.anchors.len() * (4 + 2 * PALM_KEYPOINTS);
        if regressors.data().len() != expected || logits.data().len() != self.anchors.len() {
            return Err(HandsError::OutputShape {
                model: self.model.path().display().to_string(),
                name: "regressors/classificators",
                expected: format!("{} anchors × 18 and × 1", self.anchors.len()),
                got: format!("{:?} and {:?}", regressors.shape(), logits.shape()),
            });
        }
        let raw = decode(regressors.data(), logits.data(), &self.anchors, &self.options);
        let kept = weighted_nms(raw, self.options.min_suppression_iou);
        // Undo the letterbox: normalised tensor coordinates → frame pixels.
        Ok(kept
            .into_iter()
            .map(|p| {
                let [x0, y0] = letterbox.to_frame([p.bbox[0], p.bbox[1]]);
                let [x1, y1] = letterbox.to_frame([p.bbox[2], p.bbox[3]]);
                PalmDetection {
                    score: p.score,
                    bbox: [x0, y0, x1 - x0, y1 - y0],
                    keypoints: p.keypoints.map(|k| letterbox.to_frame(k)),
                }
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn logit(p: f32) -> f32 {
        (p / (1.0 - p)).ln()
    }

    #[test]
    fn decodes_offsets_relative_to_the_anchor() {
        let anchors = ssd_anchors(&SsdAnchorOptions::palm_detection_full());
        let mut reg = vec![0f32; 2016 * 18];
        let mut logits = vec![-10f32; 2016];
        // Anchor 1158: 12×12 map, cell (1, 0), centre (1.5/12, 0.5/12).
        let i = 1158;
        logits[i] = logit(0.9);
        reg[i * 18..i * 18 + 4].copy_from_slice(&[19.2, -9.6, 48.0, 96.0]);
        reg[i * 18 + 4] = 1.92; // wrist x
        reg[i * 18 + 5] = 3.84; // wrist y
        let out = decode(&reg, &logits, &anchors, &PalmDecodeOptions::default());
        assert_eq!(out.len(), 1);
        let p = &out[0];
        assert!((p.score - 0.9).abs() < 1e-5);
        let (xc, yc) = (1.5 / 12.0 + 0.1, 0.5 / 12.0 - 0.05);
        assert!((p.bbox[0] - (xc - 0.125)).abs() < 1e-6 && (p.bbox[3] - (yc + 0.25)).abs() < 1e-6, "{:?}", p.bbox);
        assert!((p.keypoints[0][0] - (1.5 / 12.0 + 0.01)).abs() < 1e-6);
        assert!((p.keypoints[0][1] - (0.5 / 12.0 + 0.02)).abs() < 1e-6);
        // Logits far past the clip still give a finite score.
        logits[i] = 1e9;
        assert_eq!(decode(&reg, &logits, &anchors, &PalmDecodeOptions::default())[0].score, 1.0 / (1.0 + (-100f32).exp()));
    }

    #[test]
    fn weighted_nms_blends_overlaps_and_keeps_separate_palms() {
        let palm = |score: f32, x: f32| RawPalm {
            score,
            bbox: [x, 0.0, x + 1.0, 1.0],
            keypoints: [[x + 0.5, 0.5]; PALM_KEYPOINTS],
        };
        let out = weighted_nms(vec![palm(0.6, 0.2), palm(0.9, 0.0), palm(0.8, 5.0)], 0.3);
        assert_eq!(out.len(), 2);
        // Best first; its box is the score-weighted mean of the two overlapping boxes.
        assert_eq!(out[0].score, 0.9);
        let want = (0.9 * 0.0 + 0.6 * 0.2) / 1.5;
        assert!((out[0].bbox[0] - want).abs() < 1e-6, "{:?}", out[0].bbox);
        assert!((out[0].keypoints[3][0] - (want + 0.5)).abs() < 1e-6);
        assert_eq!(out[1], palm(0.8, 5.0));
        assert!(weighted_nms(Vec::new(), 0.3).is_empty());
    }

    #[test]
    fn hand_roi_matches_mediapipe_on_the_reference_palm() {
        // A palm MediaPipe 0.10.21 found in handSrc.jpg (640×480), and the ROI it derived
        // (`hand_rects_from_palm_detections`): centre (296.51, 245.06), side 733.21, 1.47396 rad.
        let palm = PalmDetection {
            score: 0.989,
            bbox: [15.189_123, 117.710_97, 282.004_36, 281.961_45],
            keypoints: [
                [22.68, 288.79],
                [279.5, 196.36],
                [282.07, 263.59],
                [272.06, 329.95],
                [252.13, 393.1],
                [71.27, 196.84],
                [160.23, 121.68],
            ],
        };
        let roi = palm.hand_roi();
        assert!((roi.center[0] - 296.5116).abs() < 0.05 && (roi.center[1] - 245.0612).abs() < 0.05, "{roi:?}");
        assert!((roi.size[0] - 733.2113).abs() < 0.05 && (roi.size[1] - 733.2113).abs() < 0.05);
        assert!((roi.rotation - 1.473_962).abs() < 2e-4);
    }
}

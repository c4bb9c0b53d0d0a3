//! rpx-core: the types and math both halves of rpx share.
//!
//! - [`recording`]: first-person RGB-D recordings in MCAP (read, write, synchronise).
//! - [`camera`]: pinhole intrinsics, distortion, projection and back-projection, depth units.
//! - [`index`]: the skill index format (content-addressed objects, root manifest, clip table) and its read-only reader.
//! - [`geometry`]: SE(3)/Sim(3), weighted Kabsch/Umeyama, seeded RANSAC, planes, pose interpolation.
//! - [`hand`]: the 21-joint hand skeleton (MediaPipe order) and `HandPose`.
//! - [`files`]: files replaced whole (temporary file + rename).

pub mod camera;
pub mod recording;
pub mod index;
pub mod geometry;
pub mod hand;
pub mod files;

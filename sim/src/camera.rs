//! Offscreen RGB + metric depth from a MuJoCo camera, with its pinhole intrinsics and its pose.
//!
//! MuJoCo renders with OpenGL (EGL here; Mesa's software device on a headless machine). Rows come
//! back bottom-up and are flipped; the depth buffer is linearised to metres along the optical axis
//! (z-depth, as a RealSense reports it). Poses follow the OpenCV optical frame (x right, y down,
//! z forward) used by `rpx_core::camera`.
//!
//! ```no_run
//! use rpx_sim::{camera::RgbdCamera, scene::{SceneXml, HEAD_CAMERA}, world::World};
//! let mut w = World::new(&SceneXml::default()).unwrap();
//! let mut cam = RgbdCamera::new(&w, HEAD_CAMERA, 640, 480).unwrap();
//! let frame = cam.render(&mut w);
//! assert_eq!(frame.depth_m.len(), 640 * 480);
//! ```
use mujoco_rs::prelude::MjvCamera;
use mujoco_rs::renderer::MjRenderer;
use nalgebra::Isometry3;
use rpx_core::camera::CameraIntrinsics;

use crate::world::{Data, Model, World};
use crate::SimError;

/// One rendered RGB-D frame (row-major, top row first).
#[derive(Debug, Clone, PartialEq)]
pub struct RgbdFrame {
    pub width: u32,
    pub height: u32,
    /// RGB8, 3 bytes per pixel.
    pub rgb: Vec<u8>,
    /// Depth along the optical axis in metres; 0 where nothing was hit within the far plane.
    pub depth_m: Vec<f32>,
}

impl RgbdFrame {
    /// Depth in millimetres as a RealSense's `16UC1` stream (0 = no data).
    pub fn depth_mm(&self) -> Vec<u16> {
        self.depth_m.iter().map(|&d| rpx_core::camera::depth_m_to_mm(d)).collect()
    }
}

/// A renderer bound to one named camera of a world's model.
pub struct RgbdCamera {
    offscreen: OffscreenRgbd,
    cam_id: usize,
    width: u32,
    height: u32,
}

impl RgbdCamera {
    /// Create the offscreen GL context and bind it to camera `name`. `width`×`height` must not
    /// exceed the model's offscreen buffer (the scene's `offscreen` size).
    pub fn new(world: &World, name: &str, width: u32, height: u32) -> Result<Self, SimError> {
        let cam_id = world.camera_id(name)?;
        let g = &world.model.vis().global;
        if width as i32 > g.offwidth || height as i32 > g.offheight {
            return Err(SimError::Render(format!(
                "{width}×{height} exceeds the model's offscreen buffer {}×{}",
                g.offwidth, g.offheight
            )));
        }
        Ok(Self { offscreen: OffscreenRgbd::new(&world.model, cam_id, width, height)?, cam_id, width, height })
    }

    pub fn width(&self) -> u32 {
        self.width
    }
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Pinhole intrinsics of the rendered image (MuJoCo's symmetric frustum: the principal point
    /// is the image centre; square pixels).
    pub fn intrinsics(&self, world: &World) -> CameraIntrinsics {
        let fovy = world.model.cam_fovy()[self.cam_id].to_radians();
        let f = (self.height as f64 / 2.0) / (fovy / 2.0).tan();
        CameraIntrinsics::pinhole(
            self.width,
            self.height,
            f,
            f,
            (self.width as f64 - 1.0) / 2.0,
            (self.height as f64 - 1.0) / 2.0,
        )
    }

    /// Camera (optical frame) → world transform, at the world's current state.
    pub fn camera_to_world(&self, world: &World) -> Isometry3<f64> {
        world.camera_pose(self.cam_id)
    }

    /// Camera (optical frame) → robot base transform: the head camera's extrinsics.
    pub fn camera_to_base(&self, world: &World) -> Isometry3<f64> {
        world.world_to_base() * self.camera_to_world(world)
    }

    /// Render the world's current state.
    pub fn render(&mut self, world: &mut World) -> RgbdFrame {
        self.offscreen.render(&mut world.data)
    }
}

/// An offscreen RGB-D renderer fixed to one camera of a model (the head camera of the robot's
/// world, the chest camera of the human recordings).
pub(crate) struct OffscreenRgbd {
    renderer: MjRenderer<Model>,
    width: u32,
    height: u32,
    /// Depth at or beyond this is the far plane: "no return".
    far: f32,
}

impl OffscreenRgbd {
    pub(crate) fn new(model: &Model, cam_id: usize, width: u32, height: u32) -> Result<Self, SimError> {
        let renderer = MjRenderer::builder()
            .width(width)
            .height(height)
            .rgb(true)
            .depth(true)
            .camera(MjvCamera::new_fixed(cam_id as u32))
            .build(model.clone())
            .map_err(|e| {
                SimError::Render(format!(
                    "offscreen OpenGL context failed ({e}); MUJOCO_GL={} (needs EGL: apt libegl1 libegl-mesa0 libgl1-mesa-dri)",
                    std::env::var("MUJOCO_GL").unwrap_or_default()
                ))
            })?;
        let far = (model.vis().map.zfar * model.stat().extent as f32) * 0.999;
        Ok(Self { renderer, width, height, far })
    }

    /// Render `data`'s state: rows top first (OpenGL's are bottom-up), depth in metres along the
    /// optical axis, 0 where nothing is nearer than the far plane.
    pub(crate) fn render(&mut self, data: &mut Data) -> RgbdFrame {
        self.renderer.sync(data);
        let (w, h) = (self.width as usize, self.height as usize);
        let mut rgb = vec![0u8; w * h * 3];
        let mut depth_m = vec![0f32; w * h];
        if let (Some(src_rgb), Some(src_d)) = (self.renderer.rgb_flat(), self.renderer.depth_flat()) {
            for row in 0..h {
                let src = h - 1 - row;
                rgb[row * w * 3..(row + 1) * w * 3].copy_from_slice(&src_rgb[src * w * 3..(src + 1) * w * 3]);
                for col in 0..w {
                    let d = src_d[src * w + col];
                    depth_m[row * w + col] = if d.is_finite() && d < self.far { d } else { 0.0 };
                }
            }
        }
        RgbdFrame { width: self.width, height: self.height, rgb, depth_m }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{SceneXml, HEAD_CAMERA, HEAD_HEIGHT, HEAD_WIDTH, TABLE_TOP_Z};
    use nalgebra::{Point3, Vector3};

    /// Back-projecting rendered depth at a known sphere's pixel lands on the sphere (≤ 5 mm).
    #[test]
    fn depth_back_projects_onto_known_object() {
        let r = 0.03;
        let centres = [[0.70, 0.05, TABLE_TOP_Z + r], [0.60, -0.15, TABLE_TOP_Z + r], [0.85, 0.18, TABLE_TOP_Z + r]];
        let mut bodies = String::new();
        for (i, c) in centres.iter().enumerate() {
            bodies.push_str(&format!(
                "<body name=\"ball{i}\" pos=\"{} {} {}\"><geom type=\"sphere\" size=\"{r}\" rgba=\"0.9 0.1 0.1 1\"/></body>\n",
                c[0], c[1], c[2]
            ));
        }
        let scene = SceneXml { bodies, ..Default::default() };
        let mut w = World::new(&scene).unwrap();
        let mut cam = RgbdCamera::new(&w, HEAD_CAMERA, HEAD_WIDTH, HEAD_HEIGHT).unwrap();
        let f = cam.render(&mut w);
        let k = cam.intrinsics(&w);
        let base_to_cam = cam.camera_to_base(&w).inverse();
        let mut red = 0;
        for px in f.rgb.chunks(3) {
            if px[0] > 120 && px[1] < 60 && px[2] < 60 {
                red += 1;
            }
        }
        assert!(red > 300, "the red balls should be visible, {red} red pixels");
        for c in centres {
            let c_cam = base_to_cam * Point3::from(c);
            let [u, v] = k.project([c_cam.x, c_cam.y, c_cam.z]).unwrap();
            let (ui, vi) = (u.round() as usize, v.round() as usize);
            let z = f.depth_m[vi * f.width as usize + ui] as f64;
            assert!(z > 0.1, "no depth at ({ui},{vi})");
            let p = Vector3::from(k.back_project(ui as f64, vi as f64, z));
            // The front surface point plus one radius along the viewing ray is the centre.
            let est = p + p.normalize() * r;
            let err = (est - c_cam.coords).norm();
            assert!(err < 0.005, "ball at {c:?}: back-projected centre off by {err} m");
        }
    }

    #[test]
    fn intrinsics_match_d415_field_of_view() {
        let w = World::new(&SceneXml::default()).unwrap();
        let cam = RgbdCamera::new(&w, HEAD_CAMERA, HEAD_WIDTH, HEAD_HEIGHT).unwrap();
        let k = cam.intrinsics(&w);
        let vfov = 2.0 * (240.0 / k.fy).atan().to_degrees();
        assert!((vfov - 42.0).abs() < 0.01, "vertical fov {vfov}");
        assert!((k.cx - 319.5).abs() < 1e-9 && (k.cy - 239.5).abs() < 1e-9);
        // Head camera looks down at the table: its optical axis has a negative z in the base frame.
        let axis = cam.camera_to_base(&w).rotation * Vector3::z();
        assert!(axis.z < -0.5 && axis.x > 0.3, "optical axis {axis}");
    }
}

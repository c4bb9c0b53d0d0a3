//! Centring a grasp on the object the live depth shows between the jaws — an addition to the
//! paper's hand-to-gripper mapping (on by default, [`crate::pipeline::Config::centre_grasps`]).
//!
//! The 2F-85 opens 85 mm between its pads; a 66 mm can leaves under 10 mm a side. A person's
//! fingertips put the grasp up to 1.7 cm from the object's middle (`rpx-sim`'s synthetic
//! grasps), and the live alignment adds its own error (0.5–1.2 cm at the can where it is
//! right, `rpx-eval`'s live alignment), so an open jaw that comes in straight can meet the
//! object's side and, pushed above its centre of mass, tip it over. Robot picks centre their
//! jaws on what is between them; so does this:
//!
//! 1. **The object**: the live depth points within `radius` of the first closed pose's grip
//!    site (horizontally), within `band` of its height, and over the table by more than
//!    `above_table` — grown from the point nearest the site by `link` (single linkage), so a
//!    neighbouring object stays out.
//! 2. **Its middle**, on the table plane: across the view (the horizontal direction
//!    perpendicular to the camera's line of sight) the middle of the points' extent; along the
//!    view, where the camera cannot see the back, the nearest point plus half the width across
//!    (a round or square object is about as deep as it is wide).
//! 3. **The shift**: the whole trajectory moves along the table so that the middle of the
//!    finger pads — `pad_depth` behind the grip site along the approach axis — comes over the
//!    object's middle (heights are kept), by at most `max_shift`: across the jaws, so that
//!    neither meets the object on the way in, and along the approach, so that the pads close
//!    on its widest chord. The paper puts the fingertips where the person's were; the pads
//!    are behind them (robosuite's 2F-85: pad centres 22 mm behind `grip_site`), and a grasp
//!    whose tips reached a can's axis held it by the pads' ends: it turned in them and fell as
//!    it was carried.
//!
//! ```
//! use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
//! use rpx_core::geometry::{Plane, Pose};
//! use rpx_executor::{gripper::GripperPose, grasp_centring::{centre_grasp, CentringParams}};
//! // A can of radius 33 mm at the origin on a table at z = 0, seen from a camera at x = −1 m;
//! // only its near half is visible. The grasp closes along x, 1 cm short of the axis.
//! let cloud: Vec<Point3<f64>> = (0..40).flat_map(|i| (0..10).map(move |k| {
//!     let a = std::f64::consts::PI * (0.5 + i as f64 / 39.0);
//!     Point3::new(0.033 * a.cos(), 0.033 * a.sin(), 0.03 + 0.005 * k as f64)
//! })).collect();
//! let closing_along_x = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -std::f64::consts::FRAC_PI_2)
//!     * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
//! let mut path = vec![GripperPose { pose: Pose::from_parts(Translation3::new(-0.01, 0.0, 0.05), closing_along_x), opening: 0.0 }];
//! let shift = centre_grasp(&mut path, &cloud, &Point3::new(-1.0, 0.0, 0.5), &Plane::horizontal(0.0), &CentringParams::default()).unwrap();
//! assert!(path[0].pose.translation.x.abs() < 0.002 && path[0].pose.translation.y.abs() < 0.002, "{shift:?}");
//! ```

use nalgebra::{Point3, Vector3};
use rpx_core::geometry::Plane;

use crate::gripper::GripperPose;

/// Settings of [`centre_grasp`] (module docs), metres.
#[derive(Debug, Clone, PartialEq)]
pub struct CentringParams {
    /// Points within this horizontal distance of the grip site are candidates.
    pub radius: f64,
    /// … and within this of the site's height over the table.
    pub band: f64,
    /// Points lower than this over the table are the table.
    pub above_table: f64,
    /// Single-linkage distance that grows the object from the point nearest the site.
    pub link: f64,
    /// Fewer object points than this: nothing is centred.
    pub min_points: usize,
    /// The largest shift applied; a larger offset is not trusted (another object).
    pub max_shift: f64,
    /// How far the middle of the finger pads lies behind the grip site along the approach axis.
    pub pad_depth: f64,
}

impl Default for CentringParams {
    fn default() -> Self {
        Self { radius: 0.07, band: 0.03, above_table: 0.012, link: 0.012, min_points: 12, max_shift: 0.035, pad_depth: 0.022 }
    }
}

/// What [`centre_grasp`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Centring {
    /// Object points found between and around the jaws.
    pub points: usize,
    /// Width of the object across the camera's view, m.
    pub width_m: f64,
    /// Shift applied along the closing axis, m (signed along the gripper's +y)…
    pub shift_m: f64,
    /// … and its whole length along the table, m.
    pub moved_m: f64,
    /// The offset was larger than `max_shift`: nothing moved.
    pub exceeded: bool,
}

/// Centre the grasp of `poses` (base frame) on the object under its first closed pose in
/// `cloud` (the live depth points in the base frame), seen from `camera` (module docs). `None`
/// when the path never closes or too few object points are there; the poses are then left as
/// they are.
pub fn centre_grasp(poses: &mut [GripperPose], cloud: &[Point3<f64>], camera: &Point3<f64>, table: &Plane, params: &CentringParams) -> Option<Centring> {
    let grasp = poses.iter().find(|g| g.is_closed())?.pose;
    let site = Point3::from(grasp.translation.vector);
    let up = table.normal.into_inner();
    let horizontal = |v: Vector3<f64>| v - up * up.dot(&v);
    let site_height = table.signed_distance(&site);
    let near: Vec<Point3<f64>> = cloud
        .iter()
        .filter(|p| {
            let h = table.signed_distance(p);
            h > params.above_table && (h - site_height).abs() <= params.band && horizontal(*p - site).norm() <= params.radius
        })
        .copied()
        .collect();
    let object = grow_from_nearest(&near, &site, params.link);
    if object.len() < params.min_points {
        return None;
    }
    // Across and along the camera's horizontal line of sight to the site.
    let along = horizontal(site - camera).try_normalize(1e-9)?;
    let across = up.cross(&along);
    let extent = |d: &Vector3<f64>| object.iter().map(|p| d.dot(&(p - site))).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    let (a_lo, a_hi) = extent(&across);
    let (v_lo, _) = extent(&along);
    let width = a_hi - a_lo;
    let middle = across * (0.5 * (a_lo + a_hi)) + along * (v_lo + 0.5 * width);
    // From the pads' middle, along the table.
    let middle = middle + horizontal(grasp.rotation * Vector3::z()) * params.pad_depth;
    let mut out = Centring { points: object.len(), width_m: width, shift_m: 0.0, moved_m: 0.0, exceeded: false };
    if middle.norm() > params.max_shift {
        out.exceeded = true;
        return Some(out);
    }
    for g in poses.iter_mut() {
        g.pose.translation.vector += middle;
    }
    out.shift_m = middle.dot(&(grasp.rotation * Vector3::y()));
    out.moved_m = middle.norm();
    Some(out)
}

/// The points connected to the one nearest `seed` by steps of at most `link`.
fn grow_from_nearest(points: &[Point3<f64>], seed: &Point3<f64>, link: f64) -> Vec<Point3<f64>> {
    let Some(first) = (0..points.len()).min_by(|&a, &b| (points[a] - seed).norm_squared().total_cmp(&(points[b] - seed).norm_squared())) else {
        return Vec::new();
    };
    // Quadratic, but over the few hundred points around one grasp.
    let mut taken = vec![false; points.len()];
    taken[first] = true;
    let mut frontier = vec![first];
    let mut out = vec![points[first]];
    while let Some(i) = frontier.pop() {
        for (j, p) in points.iter().enumerate() {
            if !taken[j] && (p - points[i]).norm() <= link {
                taken[j] = true;
                frontier.push(j);
                out.push(*p);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};
    use proptest::prelude::*;
    use rpx_core::geometry::Pose;

    /// The near half of an upright cylinder (radius `r`, centre `c` on the table z = 0) as a
    /// camera at `camera` sees it, 2 mm between points.
    fn visible_cylinder(c: Point3<f64>, r: f64, height: f64, camera: &Point3<f64>) -> Vec<Point3<f64>> {
        let mut out = Vec::new();
        let n = (2.0 * std::f64::consts::PI * r / 0.002) as usize;
        for i in 0..n {
            let a = 2.0 * std::f64::consts::PI * i as f64 / n as f64;
            let normal = Vector3::new(a.cos(), a.sin(), 0.0);
            for k in 0..(height / 0.004) as usize {
                let p = c + normal * r + Vector3::z() * (0.004 * k as f64);
                if normal.dot(&(camera - p)) > 0.0 {
                    out.push(p);
                }
            }
        }
        out
    }

    /// A grasp closing along `closing` (horizontal) approaching from above at 40°.
    fn grasp_at(site: Point3<f64>, closing: Vector3<f64>) -> GripperPose {
        let y = closing.normalize();
        let down = (-Vector3::z() * 40f64.to_radians().sin() + Vector3::z().cross(&y) * 40f64.to_radians().cos()).normalize();
        let x = y.cross(&down);
        let r = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, down]));
        GripperPose { pose: Pose::from_parts(Translation3::from(site.coords), UnitQuaternion::from_rotation_matrix(&r)), opening: 0.0 }
    }

    proptest! {
        #[test]
        fn a_grasp_off_the_can_is_brought_onto_its_axis(off in -0.015f64..0.015, heading in -1.2f64..1.2, view in -0.8f64..0.8) {
            // The can at (0.6, 0.1), the camera 1 m away in the direction `view`, 0.6 m up; the
            // grasp closes along `heading` with its site `off` from the axis along it and 0.6 of
            // that across.
            let can = Point3::new(0.6, 0.1, 0.0);
            let camera = can + Vector3::new(-view.cos(), -view.sin(), 0.0) + Vector3::z() * 0.6;
            let cloud = visible_cylinder(can, 0.033, 0.122, &camera);
            let closing = Vector3::new(heading.cos(), heading.sin(), 0.0);
            let site = can + closing * off + Vector3::z().cross(&closing) * (0.6 * off) + Vector3::z() * 0.07;
            let mut path = vec![grasp_at(site, closing), grasp_at(site + Vector3::z() * 0.1, closing)];
            let params = CentringParams::default();
            let c = centre_grasp(&mut path, &cloud, &camera, &Plane::horizontal(0.0), &params).unwrap();
            // The pads' middle within 3 mm of the axis (the sampled arc's quantisation); the
            // second pose moved alike, the site's height kept.
            let pads = path[0].pose.translation.vector - path[0].pose.rotation * Vector3::z() * params.pad_depth;
            let p = pads - can.coords;
            prop_assert!(Vector3::new(p.x, p.y, 0.0).norm() < 0.003, "{c:?}: pads {p:?}");
            let d = path[0].pose.translation.vector - can.coords;
            prop_assert!((path[1].pose.translation.vector - path[0].pose.translation.vector - Vector3::z() * 0.1).norm() < 1e-12);
            prop_assert!((d.z - 0.07).abs() < 1e-12);
        }
    }

    #[test]
    fn a_neighbour_stays_out_and_a_far_object_moves_nothing() {
        let can = Point3::new(0.6, 0.0, 0.0);
        let camera = Point3::new(-0.4, 0.0, 0.6);
        // A second can 8 cm beside it, across the view: not part of the object.
        let mut cloud = visible_cylinder(can, 0.033, 0.122, &camera);
        cloud.extend(visible_cylinder(can + Vector3::y() * 0.085, 0.033, 0.122, &camera));
        let closing = Vector3::y();
        let mut path = vec![grasp_at(can + closing * 0.01 + Vector3::z() * 0.07, closing)];
        let at_site = CentringParams { pad_depth: 0.0, ..Default::default() };
        let c = centre_grasp(&mut path, &cloud, &camera, &Plane::horizontal(0.0), &at_site).unwrap();
        assert!((c.width_m - 0.066).abs() < 0.004, "{c:?}");
        assert!(Vector3::new(path[0].pose.translation.x - 0.6, path[0].pose.translation.y, 0.0).norm() < 0.003, "{c:?}");
        // Only the table under the jaws: nothing to centre on.
        let mut bare = vec![grasp_at(can + Vector3::z() * 0.07, closing)];
        let table: Vec<Point3<f64>> = (0..400).map(|i| Point3::new(0.5 + 0.01 * (i % 20) as f64, -0.1 + 0.01 * (i / 20) as f64, 0.0)).collect();
        assert_eq!(centre_grasp(&mut bare, &table, &camera, &Plane::horizontal(0.0), &CentringParams::default()), None);
        // An object whose middle is further than max_shift: reported, not moved.
        let mut far = vec![grasp_at(can + closing * 0.05 + Vector3::z() * 0.07, closing)];
        let before = far[0].pose;
        let alone = visible_cylinder(can, 0.033, 0.122, &camera);
        let c = centre_grasp(&mut far, &alone, &camera, &Plane::horizontal(0.0), &at_site).unwrap();
        assert!(c.exceeded && far[0].pose == before, "{c:?}");
        // The pads' middle, 22 mm behind the site along an approach 40° down, is what comes
        // over the axis: the site goes on past it by 22 mm × cos 40° along the table.
        let mut deep = vec![grasp_at(can + Vector3::z() * 0.07, closing)];
        centre_grasp(&mut deep, &alone, &camera, &Plane::horizontal(0.0), &CentringParams::default()).unwrap();
        let past = deep[0].pose.translation.vector - can.coords;
        assert!((Vector3::new(past.x, past.y, 0.0).norm() - 0.022 * 40f64.to_radians().cos()).abs() < 0.003, "{past:?}");
    }
}

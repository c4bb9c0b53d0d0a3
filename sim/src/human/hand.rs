//! The person's right hand: a 21-joint skeleton in MediaPipe order driven by a few articulation
//! parameters, its rendered body (skin-coloured capsules per phalanx, a palm, forearm and upper arm
//! as MuJoCo mocap bodies), and finger closure against an object's signed distance.
//!
//! Hand frame (right hand): origin at the wrist joint, +y from the wrist to the middle MCP,
//! +z out of the palm (the side that grasps), +x towards the thumb.
//!
//! ```
//! use rpx_sim::human::hand::{HandSkeleton, HandArticulation};
//! let s = HandSkeleton::adult(1.0);
//! let open = s.joints(&HandArticulation::open());
//! let fist = s.joints(&HandArticulation::fist());
//! // Closing the fingers brings the index tip towards the palm (+z, back towards the wrist).
//! assert!(fist[8].y < open[8].y && fist[8].z > open[8].z);
//! ```
use nalgebra::{Isometry3, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3};

use rpx_core::hand::NUM_JOINTS;

/// Articulation: per finger (index, middle, ring, pinky) the MCP and PIP flexion (rad; the DIP
/// follows at 0.7 of the PIP as in a real finger), and the thumb's opposition (0 = alongside the
/// palm, 1 = across it) and flexion (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandArticulation {
    pub mcp: [f64; 4],
    pub pip: [f64; 4],
    pub thumb_opposition: f64,
    pub thumb_flex: f64,
}

impl HandArticulation {
    /// Relaxed open hand (slightly flexed, as a hand at rest is).
    pub fn open() -> Self {
        Self { mcp: [0.12; 4], pip: [0.15; 4], thumb_opposition: 0.2, thumb_flex: 0.1 }
    }
    /// Flat hand, fingers straight (pushing, wiping).
    pub fn flat() -> Self {
        Self { mcp: [0.05; 4], pip: [0.05; 4], thumb_opposition: 0.1, thumb_flex: 0.05 }
    }
    /// Closed fist.
    pub fn fist() -> Self {
        Self { mcp: [1.4; 4], pip: [1.7; 4], thumb_opposition: 0.8, thumb_flex: 0.8 }
    }
    /// Index finger pointing, the others curled (pressing a button).
    pub fn point() -> Self {
        Self { mcp: [0.05, 1.3, 1.4, 1.4], pip: [0.08, 1.6, 1.6, 1.6], thumb_opposition: 0.7, thumb_flex: 0.6 }
    }
    /// Linear blend (`s` = 0 → self, 1 → other).
    pub fn lerp(&self, other: &Self, s: f64) -> Self {
        let l = |a: f64, b: f64| a + (b - a) * s;
        Self {
            mcp: std::array::from_fn(|i| l(self.mcp[i], other.mcp[i])),
            pip: std::array::from_fn(|i| l(self.pip[i], other.pip[i])),
            thumb_opposition: l(self.thumb_opposition, other.thumb_opposition),
            thumb_flex: l(self.thumb_flex, other.thumb_flex),
        }
    }
}

/// Bone lengths and radii of one hand (metres), scaled from an adult hand.
#[derive(Debug, Clone, PartialEq)]
pub struct HandSkeleton {
    /// MCP positions of index, middle, ring, pinky and the thumb's CMC, in the hand frame.
    mcp: [Vector3<f64>; 4],
    cmc: Vector3<f64>,
    /// Splay of each finger from +y towards +x (rad).
    splay: [f64; 4],
    /// Phalanx lengths: fingers (proximal, middle, distal), thumb (metacarpal, proximal, distal).
    finger_len: [[f64; 3]; 4],
    thumb_len: [f64; 3],
    /// Capsule radii of the same bones.
    finger_r: [[f64; 3]; 4],
    thumb_r: [f64; 3],
    scale: f64,
}

/// The 15 rendered phalanges as (parent joint, child joint, radius) — MediaPipe indices.
pub const PHALANGES: [(usize, usize); 15] =
    [(1, 2), (2, 3), (3, 4), (5, 6), (6, 7), (7, 8), (9, 10), (10, 11), (11, 12), (13, 14), (14, 15), (15, 16), (17, 18), (18, 19), (19, 20)];

/// Palm half thickness (m): the palm's surface is this far along +z from the palm plane.
pub const PALM_HALF_THICKNESS: f64 = 0.014;

/// The thumb's proximal and distal phalanges, by their end joints (MediaPipe indices).
pub const THUMB_PHALANGES: [usize; 2] = [3, 4];

fn rot(axis: &Vector3<f64>, angle: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Unit::new_normalize(*axis), angle)
}

impl HandSkeleton {
    /// An adult hand (middle finger ~19 cm from the wrist) scaled by `scale`.
    pub fn adult(scale: f64) -> Self {
        let s = scale;
        let v = |x: f64, y: f64, z: f64| Vector3::new(x, y, z) * s;
        Self {
            mcp: [v(0.025, 0.088, 0.0), v(0.003, 0.091, 0.0), v(-0.017, 0.085, 0.0), v(-0.034, 0.076, 0.0)],
            cmc: v(0.021, 0.027, 0.006),
            splay: [0.07, 0.0, -0.07, -0.15],
            finger_len: [[0.041, 0.024, 0.021], [0.046, 0.028, 0.022], [0.042, 0.027, 0.021], [0.033, 0.019, 0.019]]
                .map(|b| b.map(|l| l * s)),
            thumb_len: [0.044, 0.032, 0.027].map(|l| l * s),
            // Finger thickness varies less between people than length: radii are not scaled.
            finger_r: [[0.0088, 0.0080, 0.0072], [0.0090, 0.0082, 0.0074], [0.0086, 0.0078, 0.0070], [0.0078, 0.0071, 0.0065]],
            thumb_r: [0.0115, 0.0092, 0.0082],
            scale: s,
        }
    }

    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// Capsule radius of the phalanx ending at MediaPipe joint `child`.
    pub fn radius_to(&self, child: usize) -> f64 {
        match child {
            2..=4 => self.thumb_r[child - 2],
            6..=20 => {
                let f = (child - 5) / 4;
                let k = (child - 5) % 4;
                self.finger_r[f][k.saturating_sub(1).min(2)]
            }
            _ => 0.012 * self.scale,
        }
    }

    /// Forward kinematics: the 21 joints in the hand frame.
    pub fn joints(&self, a: &HandArticulation) -> [Point3<f64>; NUM_JOINTS] {
        let mut p = [Point3::origin(); NUM_JOINTS];
        let z = Vector3::z();
        for f in 0..4 {
            let d0 = Vector3::new(self.splay[f].sin(), self.splay[f].cos(), 0.0);
            // Flexion turns the finger towards the palm side (+z) about its lateral axis.
            let k = d0.cross(&z);
            let th = [a.mcp[f], a.pip[f], 0.7 * a.pip[f]];
            let base = 5 + 4 * f;
            p[base] = Point3::from(self.mcp[f]);
            let mut angle = 0.0;
            for b in 0..3 {
                angle += th[b];
                let dir = rot(&k, angle) * d0;
                p[base + b + 1] = p[base + b] + dir * self.finger_len[f][b];
            }
        }
        // Thumb: the metacarpal swings from alongside the palm across it with opposition; the
        // MCP and IP flex towards the palm's centre.
        let o = a.thumb_opposition.clamp(0.0, 1.0);
        let d_meta = Vector3::new(0.62, 0.76, 0.18).lerp(&Vector3::new(0.22, 0.62, 0.75), o).normalize();
        let towards = Vector3::new(-0.7, 0.1, 0.7);
        let n = (towards - d_meta * d_meta.dot(&towards)).normalize();
        let k = d_meta.cross(&n);
        p[1] = Point3::from(self.cmc);
        p[2] = p[1] + d_meta * self.thumb_len[0];
        let d1 = rot(&k, a.thumb_flex) * d_meta;
        p[3] = p[2] + d1 * self.thumb_len[1];
        let d2 = rot(&k, a.thumb_flex * 2.1) * d_meta;
        p[4] = p[3] + d2 * self.thumb_len[2];
        p
    }

    /// Close each finger (and the thumb) from `from` until its phalanges touch the surface given
    /// by `sdf` (signed distance in the hand frame, m), at most to a fist. Models a grasp closing
    /// around an object instead of a fixed hand shape.
    pub fn close_on(&self, from: &HandArticulation, sdf: &dyn Fn(&Point3<f64>) -> f64) -> HandArticulation {
        let fist = HandArticulation::fist();
        // It touches where a phalanx comes within its radius of the surface.
        let touches = |a: &HandArticulation, chain: &[usize]| self.clearance(a, sdf, chain) < 0.0;
        let mut out = *from;
        for f in 0..4 {
            let chain = [6 + 4 * f, 7 + 4 * f, 8 + 4 * f];
            let mut a = *from;
            for step in 1..=40 {
                let s = step as f64 / 40.0;
                let mut b = a;
                b.mcp[f] = from.mcp[f] + (fist.mcp[f] - from.mcp[f]) * s;
                b.pip[f] = from.pip[f] + (fist.pip[f] - from.pip[f]) * s;
                if touches(&b, &chain) {
                    break;
                }
                a = b;
            }
            out.mcp[f] = a.mcp[f];
            out.pip[f] = a.pip[f];
        }
        let mut a = out;
        for step in 1..=40 {
            let s = step as f64 / 40.0;
            let mut b = a;
            b.thumb_opposition = from.thumb_opposition + (0.85 - from.thumb_opposition).max(0.0) * s;
            b.thumb_flex = from.thumb_flex + (0.7 - from.thumb_flex).max(0.0) * s;
            if touches(&b, &THUMB_PHALANGES) {
                break;
            }
            a = b;
        }
        a
    }

    /// How far the phalanges ending at `chain`'s joints stay outside the surface given by `sdf`
    /// (m; negative: sunk into it), sampled along each phalanx (each hangs off the joint before
    /// its end joint, MediaPipe order).
    pub fn clearance(&self, a: &HandArticulation, sdf: &dyn Fn(&Point3<f64>) -> f64, chain: &[usize]) -> f64 {
        let j = self.joints(a);
        chain
            .iter()
            .flat_map(|&c| (0..=4).map(move |s| (c, s as f64 / 4.0)))
            .map(|(c, t)| sdf(&(j[c - 1] + (j[c] - j[c - 1]) * t)) - self.radius_to(c))
            .fold(f64::INFINITY, f64::min)
    }

    /// Oppose the thumb across an object: of the thumb postures (opposition 0.3–1, flexion
    /// −0.3–0.8) whose proximal and distal phalanges rest on the surface given by `sdf` (within
    /// 3 mm of touching, at most 3 mm into it), the one whose tip lies nearest `target`, e.g.
    /// the point across the object from the index tip. `None` when no posture touches it.
    pub fn oppose_thumb(&self, a: &HandArticulation, sdf: &dyn Fn(&Point3<f64>) -> f64, target: &Point3<f64>) -> Option<HandArticulation> {
        let clearance = |b: &HandArticulation| self.clearance(b, sdf, &THUMB_PHALANGES);
        let mut best: Option<(f64, HandArticulation)> = None;
        for oi in 0..=28 {
            for fi in 0..=44 {
                let b = HandArticulation { thumb_opposition: 0.3 + 0.025 * oi as f64, thumb_flex: -0.3 + 0.025 * fi as f64, ..*a };
                if !(-0.003..=0.003).contains(&clearance(&b)) {
                    continue;
                }
                let d = (self.joints(&b)[4] - target).norm();
                if best.as_ref().is_none_or(|(e, _)| d < *e) {
                    best = Some((d, b));
                }
            }
        }
        best.map(|(_, b)| b)
    }
}

/// The person's arm geometry (for the rendered forearm and upper arm).
#[derive(Debug, Clone, PartialEq)]
pub struct ArmGeometry {
    pub forearm: f64,
    pub upper_arm: f64,
    /// Shoulder in the torso frame (x forward, y left, z up; origin at the chest camera).
    pub shoulder: Vector3<f64>,
}

impl ArmGeometry {
    pub fn adult(scale: f64) -> Self {
        Self { forearm: 0.27 * scale, upper_arm: 0.32 * scale, shoulder: Vector3::new(-0.05, -0.19, 0.08) }
    }

    /// Elbow position for a wrist at `wrist` and a shoulder at `shoulder` (world frame): the
    /// two-link solution with the elbow hanging down and out, as arms do. Out of reach (the
    /// person would lean or shrug), the elbow stays a forearm's length from the wrist so the
    /// visible forearm always ends at the hand.
    pub fn elbow(&self, shoulder: &Point3<f64>, wrist: &Point3<f64>, out_dir: &Vector3<f64>) -> Point3<f64> {
        let d = wrist - shoulder;
        let u = d / d.norm().max(1e-9);
        let reach = self.forearm + self.upper_arm - 1e-3;
        if d.norm() >= reach {
            return wrist - u * self.forearm;
        }
        let dist = d.norm().max(0.05);
        // Distance from the shoulder along u to the elbow's circle, and the circle's radius.
        let a = (self.upper_arm * self.upper_arm - self.forearm * self.forearm + dist * dist) / (2.0 * dist);
        let r = (self.upper_arm * self.upper_arm - a * a).max(0.0).sqrt();
        let pref = (-Vector3::z() * 0.6 + out_dir * 0.8).normalize();
        let perp = pref - u * u.dot(&pref);
        let perp = if perp.norm() < 1e-6 { u.cross(&Vector3::x()).normalize() } else { perp.normalize() };
        shoulder + u * a + perp * r
    }
}

/// Pose whose +z axis points from `from` to `to` (for a capsule along z), at `from`.
pub fn segment_pose(from: &Point3<f64>, to: &Point3<f64>) -> Isometry3<f64> {
    let d = to - from;
    let q = UnitQuaternion::rotation_between(&Vector3::z(), &d).unwrap_or_else(|| {
        // Antiparallel: half a turn about x.
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    });
    Isometry3::from_parts(Translation3::from(from.coords), q)
}

/// Colours of one person.
#[derive(Debug, Clone, PartialEq)]
pub struct Appearance {
    pub skin: [f32; 3],
    pub sleeve: [f32; 3],
    /// Sleeves rolled up: the forearm is skin.
    pub bare_forearm: bool,
}

/// Names of the mocap bodies this module adds.
pub fn bone_body(i: usize) -> String {
    format!("hand_bone{i}")
}
pub const PALM_BODY: &str = "hand_palm";
pub const FOREARM_BODY: &str = "hand_forearm";
pub const UPPER_ARM_BODY: &str = "hand_upper_arm";

fn rgba(c: [f32; 3]) -> String {
    format!("{} {} {} 1", c[0], c[1], c[2])
}

/// MJCF worldbody children for the hand, forearm and upper arm (mocap bodies, visual only:
/// contype/conaffinity 0, so nothing collides with them).
pub fn hand_mjcf(s: &HandSkeleton, arm: &ArmGeometry, look: &Appearance) -> String {
    let skin = rgba(look.skin);
    let sleeve = rgba(look.sleeve);
    let forearm_c = if look.bare_forearm { &skin } else { &sleeve };
    let vis = "contype=\"0\" conaffinity=\"0\" material=\"rpx_skin\"";
    let mut x = String::new();
    // Palm: metacarpal capsules from near the wrist to each MCP, a flattened ellipsoid between
    // them, and the wrist.
    x.push_str(&format!("<body name=\"{PALM_BODY}\" mocap=\"true\">\n"));
    let sc = s.scale;
    x.push_str(&format!(
        "  <geom type=\"ellipsoid\" pos=\"{} {} 0\" size=\"{} {} {}\" rgba=\"{skin}\" {vis}/>\n",
        -0.004 * sc,
        0.048 * sc,
        0.038 * sc,
        0.045 * sc,
        PALM_HALF_THICKNESS
    ));
    for f in 0..4 {
        let m = s.mcp[f];
        let start = Vector3::new(m.x * 0.45, 0.012 * sc, 0.0);
        x.push_str(&format!(
            "  <geom type=\"capsule\" fromto=\"{} {} {} {} {} {}\" size=\"{}\" rgba=\"{skin}\" {vis}/>\n",
            start.x, start.y, start.z, m.x, m.y, m.z, s.finger_r[f][0] * 1.05
        ));
    }
    x.push_str(&format!(
        "  <geom type=\"capsule\" fromto=\"{} 0 0 {} 0 0\" size=\"{}\" rgba=\"{skin}\" {vis}/>\n",
        -0.014 * sc,
        0.014 * sc,
        0.019 * sc
    ));
    x.push_str("</body>\n");
    for (i, (_, c)) in PHALANGES.iter().enumerate() {
        // Each phalanx body sits at its parent joint with +z along the bone; its length is the
        // skeleton's, so the capsule ends exactly at the child joint.
        let len = {
            let a = s.joints(&HandArticulation::flat());
            (a[*c] - a[PHALANGES[i].0]).norm()
        };
        x.push_str(&format!(
            "<body name=\"{}\" mocap=\"true\"><geom type=\"capsule\" fromto=\"0 0 0 0 0 {len}\" size=\"{}\" rgba=\"{skin}\" {vis}/></body>\n",
            bone_body(i),
            s.radius_to(*c)
        ));
    }
    x.push_str(&format!(
        "<body name=\"{FOREARM_BODY}\" mocap=\"true\">\n  <geom type=\"capsule\" fromto=\"0 0 0 0 0 {h}\" size=\"{r1}\" rgba=\"{forearm_c}\" {vis}/>\n  <geom type=\"capsule\" fromto=\"0 0 {h} 0 0 {l}\" size=\"{r2}\" rgba=\"{forearm_c}\" {vis}/>\n</body>\n",
        h = arm.forearm * 0.5,
        l = arm.forearm - 0.02,
        r1 = 0.032 * sc,
        r2 = 0.026 * sc,
    ));
    x.push_str(&format!(
        "<body name=\"{UPPER_ARM_BODY}\" mocap=\"true\"><geom type=\"capsule\" fromto=\"0 0 0 0 0 {l}\" size=\"{r}\" rgba=\"{sleeve}\" {vis}/></body>\n",
        l = arm.upper_arm * 1.25,
        r = 0.04 * sc
    ));
    x
}

/// Where the hand's mocap bodies go for one hand state: (body name, world pose).
pub fn hand_body_poses(
    arm: &ArmGeometry,
    wrist: &Isometry3<f64>,
    joints_world: &[Point3<f64>; NUM_JOINTS],
    shoulder_world: &Point3<f64>,
    out_dir: &Vector3<f64>,
) -> Vec<(String, Isometry3<f64>)> {
    let mut v = Vec::with_capacity(PHALANGES.len() + 3);
    v.push((PALM_BODY.to_string(), *wrist));
    for (i, (p, c)) in PHALANGES.iter().enumerate() {
        v.push((bone_body(i), segment_pose(&joints_world[*p], &joints_world[*c])));
    }
    let w = Point3::from(wrist.translation.vector);
    let elbow = arm.elbow(shoulder_world, &w, out_dir);
    v.push((FOREARM_BODY.to_string(), segment_pose(&elbow, &w)));
    // The upper arm's capsule runs back from the elbow (longer than the bone: it reaches into
    // the shoulder even when the arm is stretched beyond its length).
    v.push((UPPER_ARM_BODY.to_string(), segment_pose(&elbow, shoulder_world)));
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bone_lengths_do_not_change_with_articulation() {
        let s = HandSkeleton::adult(1.0);
        let a = s.joints(&HandArticulation::open());
        let b = s.joints(&HandArticulation::fist());
        for (p, c) in PHALANGES {
            let la = (a[c] - a[p]).norm();
            let lb = (b[c] - b[p]).norm();
            assert!((la - lb).abs() < 1e-12, "bone {p}-{c}: {la} vs {lb}");
        }
        // Middle finger from the wrist: an adult's 17-20 cm.
        let tip = a[12].coords.norm();
        assert!((0.16..0.21).contains(&tip), "middle tip {tip} m from the wrist");
        // The thumb is on the +x side.
        assert!(a[4].x > 0.03 && a[20].x < -0.02);
    }

    #[test]
    fn closing_on_a_cylinder_stops_at_its_surface() {
        let s = HandSkeleton::adult(1.0);
        // A vertical can (axis along the hand's x) in front of the palm.
        let (r, c) = (0.033, Point3::new(0.0, 0.075, PALM_HALF_THICKNESS + 0.033 + 0.004));
        let sdf = |p: &Point3<f64>| ((p.y - c.y).powi(2) + (p.z - c.z).powi(2)).sqrt() - r;
        let a = s.close_on(&HandArticulation::open(), &sdf);
        let j = s.joints(&a);
        for f in 0..4 {
            assert!(a.mcp[f] > 0.3, "finger {f} should close around the can: mcp {}", a.mcp[f]);
            for c in [6 + 4 * f, 7 + 4 * f, 8 + 4 * f] {
                assert!(sdf(&j[c]) > s.radius_to(c) * 0.5, "joint {c} inside the can");
            }
        }
        let closest = (5..21).map(|i| sdf(&j[i])).fold(f64::INFINITY, f64::min);
        assert!(closest < 0.02, "fingers stopped {closest} m short of the can");
    }

    #[test]
    fn elbow_keeps_arm_lengths() {
        let arm = ArmGeometry::adult(1.0);
        let sh = Point3::new(0.0, 0.0, 0.0);
        let w = Point3::new(0.35, -0.1, -0.2);
        let e = arm.elbow(&sh, &w, &-Vector3::y());
        assert!(((e - sh).norm() - arm.upper_arm).abs() < 1e-6);
        assert!(((w - e).norm() - arm.forearm).abs() < 1e-6);
        assert!(e.z < -0.05, "elbow hangs down: {e}");
    }
}

//! The embedded describer: a caption built from what the compiler measured, for builds without a
//! VLM. Nothing that ships offline captions video (MODELS.md), so instead of a learnt captioner
//! this classifies the motion primitive from the clip's metric hand trajectory (the `hand3d`
//! stage's M, first camera frame) with hand-written rules over a few features, and names the
//! colour and size of what the fingertips first touch in the clip's first frame.
//!
//! Features (palm centre = mean of the wrist and the four finger MCPs; "up" = the table's normal):
//! grip aperture (thumb tip–index tip), whether a grip closes — the fingers curling, not
//! straightening, as the aperture shrinks — while the hand is nearly still and stays closed (to
//! the end, or for a while before it lets go), or starts closed and opens at the end of a
//! descent; the lift, palm rotation and swing of the hand's forward axis while the grip holds
//! (the swing only while the hand rises: a hinge turns the hand as it lifts); direction reversals
//! along the motion's principal axes (back-and-forth); the stroke of the clip's last 40%; the
//! index finger's extension against the other fingers' where the hand dwells (pointing).
//!
//! Measured: synthetic trajectories of the paper's tasks with 5 mm joint noise, approach and
//! leave-again phases (`tests/compiler_descriptors.rs`): 120/120. On the 8 clips the full
//! `rplusx` pipeline found in two `rpx-sim record-human` recordings of the eight tasks (seeds 3
//! and 11, 320×240): 5/8 (phone, beer, light, wipe, wipe right; a phone read as push, a box lid
//! and a can — clips of 1.5–2.3 s, fragments of the task where the hand tracker lost the hand —
//! as grasp and press). Captions v4 (the fingers must curl for a grip; swing only while rising;
//! a hold may be let go; pointing where the hand dwells), `rpx-eval quick` (4 tasks × 2 demos,
//! device hand tracking): 8/8 clips on each of seeds 1, 2 and 3 (v3: 5, 7 and 5 of 8 — pointing
//! hands relaxing after the light switch read as grasps, a can carried back down to the hip read
//! as a lid swung open); over all eight tasks (seeds 4 and 5, 2 demos each, 34 clips) 28/34
//! (v3: 21/34; the rest: three phones and three fragments of box openings, as pushes).
//! Captions v6 (a wipe needs four turns, not three), the full eval's 81 clips (8 tasks × 10
//! demos, seed 1): 65/81 (v5: 53/81; the rest, as pushes: 8 box openings, 7 phone pickups, a can).
//! The same v6 rules on hand3d v4's trajectories (clip ends carried on rigidly, where each joint
//! extrapolated at its own velocity had spread the hand to 26 cm apertures; device depth
//! corrected): 73/81 (as pushes: 6 phone pickups, a box opening and a 16-frame fragment of a can).
//! Known confusions: a drawer pulled straight reads as a grasp; a wipe needs four turns along
//! the palm's plane; a grasp whose aperture barely changes and whose fingers hardly curl (a phone
//! pinched from above) goes unseen, and so does a fragment of a clip without the grip.
//!
//! ```
//! use rpx_compiler::stages::captions::describe::{caption, Appearance, Primitive};
//! let a = Appearance { colour: Some("red"), size: Some("small"), surface: false };
//! assert_eq!(caption(Primitive::Grasp, &a), "grasp and lift a small red object");
//! ```
use rpx_core::camera::CameraIntrinsics;
use rpx_core::recording::{ColorImage, DepthImage};

/// The interaction types the executor maps to gripper behaviours.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Primitive {
    Grasp,
    Place,
    Push,
    Press,
    Wipe,
    Open,
    Rotate,
}

impl Primitive {
    pub const ALL: [Primitive; 7] = [Primitive::Grasp, Primitive::Place, Primitive::Push, Primitive::Press, Primitive::Wipe, Primitive::Open, Primitive::Rotate];

    /// The name stored in `CaptionDoc::primitive`.
    pub fn as_str(self) -> &'static str {
        match self {
            Primitive::Grasp => "grasp",
            Primitive::Place => "place",
            Primitive::Push => "push",
            Primitive::Press => "press",
            Primitive::Wipe => "wipe",
            Primitive::Open => "open",
            Primitive::Rotate => "rotate",
        }
    }

    pub fn parse(s: &str) -> Option<Primitive> {
        Primitive::ALL.into_iter().find(|p| p.as_str() == s)
    }
}

/// What the rules look at; public so a misclassification can be explained.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MotionFeatures {
    /// Aperture (m): largest, at the start and at the end (medians of the first / last 15%).
    pub aperture_max: f32,
    pub aperture_start: f32,
    pub aperture_end: f32,
    /// Frame where a grip that stays closed closed (aperture crossed half-way down) while the
    /// hand was nearly still (a grasp stops the hand; a hand relaxing as it leaves does not), if any.
    pub close_frame: Option<usize>,
    /// Palm speed around that crossing over the clip's peak palm speed.
    pub speed_at_close: f32,
    /// How much the four fingers curled from the widest aperture to the first frames after that
    /// crossing (drop of their mean straightness, tip–MCP distance / finger length). A hand closing on
    /// something curls its fingers; an aperture that shrinks while the fingers straighten is the
    /// thumb coming back from across the palm, e.g. a pointing hand relaxing after a press.
    pub curl_at_close: f32,
    /// Frame where a grip held from the start opened, if any.
    pub open_frame: Option<usize>,
    /// Around that opening: how far the palm came down before it (m), and the share of the
    /// clip's palm path travelled after it (a release ends the motion; a hand that merely
    /// flattens on the way to push or wipe travels on).
    pub descent_before_open: f32,
    pub path_after_open_frac: f32,
    /// After the grip closed: rise of the palm along up, palm rotation, swing of the hand's
    /// forward axis (wrist → middle MCP; steadier than the palm normal on noisy joints) while
    /// the palm rises to its highest point (a lid swung about its hinge turns the hand as it
    /// rises; an object lifted and carried away does not, and the hand turning as it lowers to
    /// the body afterwards says nothing about a hinge), palm displacement (m, °).
    pub lift_after_close: f32,
    pub rotation_after_close_deg: f32,
    pub swing_after_close_deg: f32,
    pub displacement_after_close: f32,
    /// Whole clip: palm path length and net displacement (m), largest palm rotation from the start.
    pub path: f32,
    pub displacement: f32,
    pub rotation_deg: f32,
    /// Direction reversals (legs ≥ `REVERSAL_M`) along the better of the two principal axes of
    /// the palm path projected onto the plane of the palm (its mean normal over the clip): a
    /// wiping hand slides along the surface its palm lies on; a hand pushing a door and drawing
    /// back moves along its palm's normal.
    pub reversals: u32,
    /// Largest distance of the palm from where the clip's last 40% started (the stroke, m).
    pub stroke: f32,
    /// Median straightness (tip–MCP distance / finger length) of the index and of the other three
    /// over the longest run of frames where the palm is nearly still (the whole clip if it hardly
    /// ever is).
    pub index_extension: f32,
    pub others_extension: f32,
}

/// A back-and-forth leg must be at least this long to count (m): rules out tremor and noise.
pub const REVERSAL_M: f32 = 0.03;
/// Turns a wipe needs. Coming into view, a reach or a push and drawing back, and leaving again
/// make up to three (every box opening, rack or microwave push and phone pickup of the full
/// eval's 81 clips, seed 1, that read as a wipe had exactly three); its 10 wipes had 5–7.
pub const WIPE_TURNS: u32 = 4;
/// A grip closes (or opens) when the aperture changes by at least this much (m)…
pub const GRIP_CHANGE_M: f32 = 0.02;
/// …and by at least this fraction of the largest aperture.
pub const GRIP_CHANGE_FRAC: f32 = 0.25;
/// A grip closes on something while the palm moves at most this fraction of its peak speed.
pub const STILL_FRAC: f32 = 0.35;
/// A grip closes only if the fingers straighten by less than this while the aperture closes
/// (mean finger straightness, 0–1): about twice what joint noise leaves in its medians.
pub const GRIP_STRAIGHTEN_MAX: f32 = 0.08;
/// A grip released again before the clip ends must curl the fingers by at least this much.
pub const GRIP_CURL_MIN: f32 = 0.05;

type V3 = [f32; 3];

fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: V3) -> f32 {
    dot(a, a).sqrt()
}
fn cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
fn unit(a: V3) -> V3 {
    let n = norm(a).max(1e-9);
    [a[0] / n, a[1] / n, a[2] / n]
}

/// Centred moving average over `2·r + 1` samples (shorter at the ends): hand3d's joints carry a
/// few millimetres of noise that would otherwise count as reversals and grip changes.
fn smooth<T: Copy>(x: &[T], r: usize, add: impl Fn(&mut [f32], T), out: impl Fn(&[f32]) -> T, dim: usize) -> Vec<T> {
    (0..x.len())
        .map(|i| {
            let (a, b) = (i.saturating_sub(r), (i + r).min(x.len() - 1));
            let mut acc = vec![0.0f32; dim];
            for v in &x[a..=b] {
                add(&mut acc, *v);
            }
            acc.iter_mut().for_each(|s| *s /= (b - a + 1) as f32);
            out(&acc)
        })
        .collect()
}

fn median(mut v: Vec<f32>) -> f32 {
    if v.is_empty() {
        return 0.0;
    }
    let m = v.len() / 2;
    *v.select_nth_unstable_by(m, f32::total_cmp).1
}

/// Palm frame (forward = wrist → middle MCP, normal of the palm, lateral) as rows.
fn palm_frame(j: &[V3; 21]) -> [V3; 3] {
    let f = unit(sub(j[9], j[0]));
    let n = unit(cross(sub(j[5], j[0]), sub(j[17], j[0])));
    let l = unit(cross(n, f));
    let n = cross(f, l);
    [f, l, n]
}

/// Angle (°) of the rotation taking frame `a` to frame `b`.
fn rotation_deg(a: &[V3; 3], b: &[V3; 3]) -> f32 {
    // trace(Aᵀ B) for row-stacked orthonormal frames = Σ a_i · b_i.
    let tr = dot(a[0], b[0]) + dot(a[1], b[1]) + dot(a[2], b[2]);
    ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

fn extension(j: &[V3; 21], mcp: usize) -> f32 {
    let len = norm(sub(j[mcp + 1], j[mcp])) + norm(sub(j[mcp + 2], j[mcp + 1])) + norm(sub(j[mcp + 3], j[mcp + 2]));
    norm(sub(j[mcp + 3], j[mcp])) / len.max(1e-6)
}

/// Reversals of `x` with hysteresis `h`: a leg counts once it runs `h` from the last extreme.
fn reversals(x: &[f32], h: f32) -> u32 {
    let Some(&first) = x.first() else { return 0 };
    let (mut dir, mut ext, mut count) = (0i8, first, 0u32);
    for &v in x {
        match dir {
            0 if (v - ext).abs() >= h => {
                dir = if v > ext { 1 } else { -1 };
                ext = v;
            }
            0 => {}
            1 if v > ext => ext = v,
            -1 if v < ext => ext = v,
            d if (v - ext).abs() >= h => {
                count += 1;
                dir = -d;
                ext = v;
            }
            _ => {}
        }
    }
    count
}

/// The longest run of consecutive `true`s (the first of equally long ones; empty if none).
fn longest_run(x: &[bool]) -> std::ops::Range<usize> {
    let (mut best, mut start) = (0..0, None);
    for (t, &v) in x.iter().chain(std::iter::once(&false)).enumerate() {
        match (v, start) {
            (true, None) => start = Some(t),
            (false, Some(a)) => {
                if t - a > best.len() {
                    best = a..t;
                }
                start = None;
            }
            _ => {}
        }
    }
    best
}

/// Principal axes (unit, by decreasing variance) of points, by power iteration with deflation.
fn principal_axes(p: &[V3]) -> Vec<V3> {
    let n = p.len().max(1) as f32;
    let c = p.iter().fold([0.0; 3], |a, q| [a[0] + q[0] / n, a[1] + q[1] / n, a[2] + q[2] / n]);
    let mut cov = [[0.0f32; 3]; 3];
    for q in p {
        let d = sub(*q, c);
        for (i, row) in cov.iter_mut().enumerate() {
            for (k, v) in row.iter_mut().enumerate() {
                *v += d[i] * d[k];
            }
        }
    }
    let mut axes = Vec::new();
    for seed in [[1.0, 0.3, 0.2], [0.2, 1.0, 0.3], [0.3, 0.2, 1.0]] {
        let mut v: V3 = seed;
        for _ in 0..50 {
            let mut w = [dot(cov[0], v), dot(cov[1], v), dot(cov[2], v)];
            for a in &axes {
                let d = dot(w, *a);
                w = sub(w, [a[0] * d, a[1] * d, a[2] * d]);
            }
            if norm(w) < 1e-12 {
                break;
            }
            v = unit(w);
        }
        axes.push(v);
    }
    axes
}

/// The features of a trajectory (`joints[t]` in MediaPipe order, metres) with `up` the unit
/// normal of the supporting surface.
pub fn features(joints: &[[V3; 21]], up: V3) -> MotionFeatures {
    let n = joints.len();
    if n < 2 {
        return MotionFeatures::default();
    }
    let up = unit(up);
    let r = (n / 30).clamp(1, 3);
    let palm_raw: Vec<V3> = joints.iter().map(|j| [0, 5, 9, 13, 17].iter().fold([0.0; 3], |a, &k| [a[0] + j[k][0] / 5.0, a[1] + j[k][1] / 5.0, a[2] + j[k][2] / 5.0])).collect();
    let palm = smooth(&palm_raw, r, |a, v: V3| (0..3).for_each(|i| a[i] += v[i]), |a| [a[0], a[1], a[2]], 3);
    let aperture_raw: Vec<f32> = joints.iter().map(|j| norm(sub(j[4], j[8]))).collect();
    let ap = smooth(&aperture_raw, r, |a, v: f32| a[0] += v, |a| a[0], 1);
    let frames: Vec<[V3; 3]> = joints.iter().map(palm_frame).collect();
    let fwd_raw: Vec<V3> = frames.iter().map(|f| f[0]).collect();
    let fwd: Vec<V3> = smooth(&fwd_raw, r, |a, v: V3| (0..3).for_each(|i| a[i] += v[i]), |a| unit([a[0], a[1], a[2]]), 3);

    let tail = (n * 15 / 100).max(1);
    let aperture_start = median(ap[..tail].to_vec());
    let aperture_end = median(ap[n - tail..].to_vec());
    let aperture_max = ap.iter().copied().fold(0.0, f32::max);
    let big_change = |d: f32| d >= GRIP_CHANGE_M && d >= GRIP_CHANGE_FRAC * aperture_max;

    // A grip that closes and stays closed: the end is well below the largest aperture before it.
    let speed: Vec<f32> = (0..n).map(|t| norm(sub(palm[(t + 1).min(n - 1)], palm[t.saturating_sub(1)])) / ((t + 1).min(n - 1) - t.saturating_sub(1)).max(1) as f32).collect();
    let speed = smooth(&speed, r + 1, |a, v: f32| a[0] += v, |a| a[0], 1);
    let peak_speed = speed.iter().copied().fold(0.0, f32::max).max(1e-6);
    let peak = ap.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map(|(i, _)| i).unwrap_or(0);
    let held_to_end = big_change(aperture_max - aperture_end) && peak < n - tail;
    // Otherwise a grip may close and open again before the clip ends (a lid let go once it is
    // up): the aperture comes down half-way to its held level (its 20th percentile) and stays
    // there a while. `release` is the last frame of the hold.
    let (crossing, release) = if held_to_end {
        let half = (aperture_max + aperture_end) / 2.0;
        (Some((peak..n).find(|&t| ap[t] <= half).unwrap_or(peak)), n - 1)
    } else {
        let mut sorted = ap.clone();
        sorted.sort_by(f32::total_cmp);
        let held = sorted[n / 5];
        let half = (aperture_max + held) / 2.0;
        let down = (1..n).find(|&t| ap[t] <= half && ap[..t].iter().any(|&a| a > half));
        let up = down.map(|c| (c..n).find(|&t| ap[t] > half).map_or(n - 1, |t| t - 1));
        match (down, up) {
            (Some(c), Some(r)) if big_change(aperture_max - held) && r - c + 1 >= (n / 8).max(4) => (Some(c), r),
            _ => (None, n - 1),
        }
    };
    let speed_at_close = crossing.map(|c| {
        let w = (n / 30).clamp(2, 5);
        speed[c.saturating_sub(w)..=(c + w).min(n - 1)].iter().copied().fold(f32::MAX, f32::min) / peak_speed
    }).unwrap_or(0.0);
    // Mean straightness of the four fingers per frame, and how much it fell from around the
    // widest aperture to the first frames of the hold (the curling goes on past the crossing).
    let fingers: Vec<f32> = joints.iter().map(|j| [5usize, 9, 13, 17].iter().map(|&m| extension(j, m)).sum::<f32>() / 4.0).collect();
    let curl_at_close = crossing.map(|c| {
        let w = (n / 30).clamp(2, 5);
        let peak = ap[..=c].iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map(|(i, _)| i).unwrap_or(0);
        let before = median(fingers[peak.saturating_sub(w)..=(peak + w).min(c)].to_vec());
        let after = median(fingers[c..=(c + 4 * w).min(release)].to_vec());
        before - after
    }).unwrap_or(0.0);
    // A hold that is released again is weaker evidence than a grip kept to the end (a hand
    // also narrows for a moment as it changes posture): there the fingers must visibly curl.
    let curled_enough = if held_to_end { curl_at_close > -GRIP_STRAIGHTEN_MAX } else { curl_at_close >= GRIP_CURL_MIN };
    let close_frame = crossing.filter(|_| speed_at_close <= STILL_FRAC && curled_enough);
    // A grip held from the start that opens.
    let open_frame = {
        let half = (aperture_start + aperture_end) / 2.0;
        (close_frame.is_none() && big_change(aperture_end - aperture_start)).then(|| (0..n).find(|&t| ap[t] >= half).unwrap_or(0))
    };

    let (mut lift_after_close, mut rotation_after_close_deg, mut displacement_after_close) = (0.0, 0.0, 0.0);
    let mut swing_after_close_deg = 0.0;
    if let Some(c) = close_frame {
        // While the grip holds (to the release, if the hand lets go within the clip).
        let top = (c..=release).max_by(|&a, &b| dot(palm[a], up).total_cmp(&dot(palm[b], up))).unwrap_or(c);
        swing_after_close_deg = fwd[c..=top].iter().map(|f| dot(*f, fwd[c]).clamp(-1.0, 1.0).acos().to_degrees()).fold(0.0, f32::max);
        lift_after_close = dot(sub(palm[top], palm[c]), up);
        rotation_after_close_deg = frames[c..=release].iter().map(|f| rotation_deg(&frames[c], f)).fold(0.0, f32::max);
        displacement_after_close = norm(sub(palm[release], palm[c]));
    }
    let path: f32 = palm.windows(2).map(|w| norm(sub(w[1], w[0]))).sum();
    let (mut descent_before_open, mut path_after_open_frac) = (0.0, 0.0);
    if let Some(o) = open_frame {
        let h = |p: &V3| dot(*p, up);
        descent_before_open = palm[..=o].iter().map(h).fold(f32::MIN, f32::max) - h(&palm[o]);
        path_after_open_frac = palm[o..].windows(2).map(|w| norm(sub(w[1], w[0]))).sum::<f32>() / path.max(1e-6);
    }
    let displacement = norm(sub(palm[n - 1], palm[0]));
    let rotation_deg_max = frames.iter().map(|f| rotation_deg(&frames[0], f)).fold(0.0, f32::max);
    // Back-and-forth is along the surface the palm lies on: the palm path projected onto the
    // palm's plane. For a hand flat on the table that is the table plane (a hand that comes
    // down, lifts and leaves turns around vertically, not along the table); for a hand pushing
    // a door shut, coming into view, pushing and drawing back turn around along the palm's
    // normal and drop out. The normals' signs follow the middle frame's (they never flip
    // within a clip, and a sign taken from `up` is arbitrary for an upright palm).
    let mid = frames[n / 2][2];
    let sum = frames.iter().fold([0.0; 3], |a, f| {
        let s = if dot(f[2], mid) < 0.0 { -1.0 } else { 1.0 };
        [a[0] + s * f[2][0], a[1] + s * f[2][1], a[2] + s * f[2][2]]
    });
    let plane_normal = if norm(sum) > 1e-6 { unit(sum) } else { up };
    let flat: Vec<V3> = palm.iter().map(|p| sub(*p, [plane_normal[0] * dot(*p, plane_normal), plane_normal[1] * dot(*p, plane_normal), plane_normal[2] * dot(*p, plane_normal)])).collect();
    let reversals = principal_axes(&flat).iter().take(2).map(|a| reversals(&flat.iter().map(|p| dot(*p, *a)).collect::<Vec<_>>(), REVERSAL_M)).max().unwrap_or(0);
    let s0 = n * 6 / 10;
    let stroke = palm[s0..].iter().map(|p| norm(sub(*p, palm[s0]))).fold(0.0, f32::max);
    // The hand's posture where it dwells (the longest run of frames with the palm nearly still:
    // at the contact), so that a relaxed hand coming into view and leaving again does not
    // outvote a short press; the whole clip when it never dwells long enough to judge.
    let dwell = longest_run(&speed.iter().map(|&v| v <= STILL_FRAC * peak_speed).collect::<Vec<_>>());
    let posture = if dwell.len() >= (n / 10).max(3) { dwell } else { 0..n };
    let index_extension = median(joints[posture.clone()].iter().map(|j| extension(j, 5)).collect());
    let others_extension = median(joints[posture].iter().map(|j| (extension(j, 9) + extension(j, 13) + extension(j, 17)) / 3.0).collect());
    MotionFeatures {
        aperture_max,
        aperture_start,
        aperture_end,
        close_frame,
        speed_at_close,
        curl_at_close,
        open_frame,
        descent_before_open,
        path_after_open_frac,
        lift_after_close,
        rotation_after_close_deg,
        swing_after_close_deg,
        displacement_after_close,
        path,
        displacement,
        rotation_deg: rotation_deg_max,
        reversals,
        stroke,
        index_extension,
        others_extension,
    }
}

/// The rules, in order of how distinctive the evidence is.
pub fn classify(f: &MotionFeatures) -> Primitive {
    if f.close_frame.is_some() {
        // Holding something: swung up about a hinge (the hand's forward axis turns while it
        // rises) → open; turned in place about that axis → rotate; anything else → grasp (a
        // drawer pulled straight reads as a grasp: on noisy tracks a pull and carrying a grasped
        // object towards the body look alike, and grasps are the commoner task).
        if f.swing_after_close_deg >= 40.0 && f.displacement_after_close >= 0.04 && f.lift_after_close >= 0.03 {
            return Primitive::Open;
        }
        if f.rotation_after_close_deg >= 60.0 && f.swing_after_close_deg < 25.0 && f.displacement_after_close < 0.04 {
            return Primitive::Rotate;
        }
        return Primitive::Grasp;
    }
    // Set down and let go: the hand came down, opened, and the motion ended there.
    if f.open_frame.is_some() && f.descent_before_open >= 0.03 && f.path_after_open_frac <= 0.35 {
        return Primitive::Place;
    }
    // Pointing: the index straight, the other fingers curled.
    if f.index_extension >= 0.9 && f.others_extension <= 0.75 {
        return Primitive::Press;
    }
    // Back and forth, again and again: more turns than coming into view, a stroke and drawing
    // back, and leaving again make (WIPE_TURNS).
    if f.reversals >= WIPE_TURNS {
        return Primitive::Wipe;
    }
    if f.stroke < 0.05 {
        Primitive::Press
    } else {
        Primitive::Push
    }
}

/// The frame and position of the first contact. A grip holds its object between thumb and index:
/// their tips' midpoint where the grip closes (at the start, for a release). Otherwise the first
/// frame where a fingertip (index, thumb, middle) reaches the surface the first frame saw along
/// its ray (within 2.5 cm), else where the index tip is farthest from where it started.
pub fn contact(joints: &[[V3; 21]], f: &MotionFeatures, depth: Option<(&DepthImage, &CameraIntrinsics)>) -> Option<(usize, V3)> {
    if joints.is_empty() {
        return None;
    }
    let mid = |j: &[V3; 21]| [(j[4][0] + j[8][0]) / 2.0, (j[4][1] + j[8][1]) / 2.0, (j[4][2] + j[8][2]) / 2.0];
    if let Some(c) = f.close_frame {
        return Some((c, mid(&joints[c])));
    }
    if f.open_frame.is_some() && classify(f) == Primitive::Place {
        return Some((0, mid(&joints[0])));
    }
    if let Some((d, k)) = depth {
        for (t, j) in joints.iter().enumerate() {
            for tip in [8usize, 4, 12] {
                let p = j[tip];
                let Some([u, v]) = k.project([p[0] as f64, p[1] as f64, p[2] as f64]) else { continue };
                let (x, y) = (u.round(), v.round());
                if x < 0.0 || y < 0.0 {
                    continue;
                }
                if let Some(z) = d.metres_at(x as u32, y as u32) {
                    if (p[2] - z).abs() <= 0.025 {
                        return Some((t, p));
                    }
                }
            }
        }
    }
    let start = joints[0][8];
    let t = (0..joints.len()).max_by(|&a, &b| norm(sub(joints[a][8], start)).total_cmp(&norm(sub(joints[b][8], start))))?;
    Some((t, joints[t][8]))
}

/// Appearance words of the touched region.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Appearance {
    pub colour: Option<&'static str>,
    /// "small" (< 12 cm across) or "large" (≥ 35 cm); nothing in between.
    pub size: Option<&'static str>,
    /// The region runs past 40 cm: a surface (table, wall) rather than an object.
    pub surface: bool,
}

/// A basic colour name of an RGB colour (hue bins on HSV; greys by value).
pub fn colour_name(rgb: [u8; 3]) -> &'static str {
    let [r, g, b] = rgb.map(|c| c as f32 / 255.0);
    let (max, min) = (r.max(g).max(b), r.min(g).min(b));
    let (v, s) = (max, if max > 0.0 { (max - min) / max } else { 0.0 });
    if v < 0.2 {
        return "black";
    }
    if s < 0.2 {
        return if v > 0.8 { "white" } else { "grey" };
    }
    let d = max - min;
    let h = if max == r { 60.0 * ((g - b) / d).rem_euclid(6.0) } else if max == g { 60.0 * ((b - r) / d + 2.0) } else { 60.0 * ((r - g) / d + 4.0) };
    match h {
        h if !(15.0..345.0).contains(&h) => if v < 0.5 { "brown" } else { "red" },
        h if h < 40.0 => if v < 0.6 { "brown" } else { "orange" },
        h if h < 70.0 => "yellow",
        h if h < 170.0 => "green",
        h if h < 260.0 => "blue",
        h if h < 300.0 => "purple",
        _ => "pink",
    }
}

/// Colour and size of the region around `point` (first camera frame) in the first frame: the
/// median colour within ~1.5 cm of its pixel (pixels more than 4 cm nearer, e.g. the hand in front,
/// left out), and the extent of the connected region of similar colour and continuous depth.
pub fn appearance(color: &ColorImage, depth: &DepthImage, k: &CameraIntrinsics, point: V3) -> Appearance {
    let Some([u, v]) = k.project([point[0] as f64, point[1] as f64, point[2] as f64]) else { return Appearance::default() };
    let (w, h) = (color.width as i64, color.height as i64);
    let (cx, cy) = (u.round() as i64, v.round() as i64);
    if cx < 0 || cy < 0 || cx >= w || cy >= h {
        return Appearance::default();
    }
    let z = point[2].max(0.05);
    let depth_at = |x: i64, y: i64| if depth.width == color.width && depth.height == color.height { depth.metres_at(x as u32, y as u32) } else { None };
    let rad = ((k.fx as f32 * 0.015 / z).round() as i64).max(2);
    let mut px: [Vec<u8>; 3] = [vec![], vec![], vec![]];
    for y in (cy - rad).max(0)..=(cy + rad).min(h - 1) {
        for x in (cx - rad).max(0)..=(cx + rad).min(w - 1) {
            if depth_at(x, y).is_some_and(|d| d < z - 0.04) {
                continue;
            }
            if let Some(c) = color.pixel(x as u32, y as u32) {
                (0..3).for_each(|i| px[i].push(c[i]));
            }
        }
    }
    if px[0].is_empty() {
        return Appearance::default();
    }
    let med = |mut v: Vec<u8>| {
        let m = v.len() / 2;
        *v.select_nth_unstable(m).1
    };
    let [r, g, b] = px;
    let mean = [med(r), med(g), med(b)];

    // Flood fill of similar colour and continuous depth, bounded by a 40 cm window.
    let limit = (k.fx as f32 * 0.4 / z).round() as i64;
    let similar = |c: [u8; 3]| (0..3).map(|i| (c[i] as f32 - mean[i] as f32).powi(2)).sum::<f32>().sqrt() < 45.0;
    let (x0, y0, x1, y1) = ((cx - limit).max(0), (cy - limit).max(0), (cx + limit).min(w - 1), (cy + limit).min(h - 1));
    let ww = (x1 - x0 + 1) as usize;
    let mut seen = vec![false; ww * (y1 - y0 + 1) as usize];
    let mut stack = vec![(cx, cy)];
    let (mut bx0, mut by0, mut bx1, mut by1) = (cx, cy, cx, cy);
    let mut touches_limit = false;
    while let Some((x, y)) = stack.pop() {
        let i = (y - y0) as usize * ww + (x - x0) as usize;
        if seen[i] {
            continue;
        }
        seen[i] = true;
        let (c, d) = (color.pixel(x as u32, y as u32).unwrap_or([0; 3]), depth_at(x, y));
        if !similar(c) {
            continue;
        }
        (bx0, by0, bx1, by1) = (bx0.min(x), by0.min(y), bx1.max(x), by1.max(y));
        if x == x0 || y == y0 || x == x1 || y == y1 {
            touches_limit = true;
        }
        for (nx, ny) in [(x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)] {
            if nx < x0 || ny < y0 || nx > x1 || ny > y1 {
                continue;
            }
            // A depth jump of more than 3 cm between neighbours is an object edge.
            let nd = depth_at(nx, ny);
            if let (Some(a), Some(b)) = (d, nd) {
                if (a - b).abs() > 0.03 {
                    continue;
                }
            }
            stack.push((nx, ny));
        }
    }
    let extent_m = ((bx1 - bx0 + 1).max(by1 - by0 + 1)) as f32 * z / k.fx as f32;
    let surface = touches_limit;
    let size = if surface {
        None
    } else if extent_m < 0.12 {
        Some("small")
    } else if extent_m >= 0.35 {
        Some("large")
    } else {
        None
    };
    Appearance { colour: Some(colour_name(mean)), size, surface }
}

/// The caption text of a primitive on a described region.
pub fn caption(p: Primitive, a: &Appearance) -> String {
    let words: Vec<&str> = [a.size, a.colour].into_iter().flatten().collect();
    // Only a wipe names a surface: what one grasps, pushes or opens is an object even when its
    // colour runs on past the measured window.
    let noun = |n: &str| if words.is_empty() { n.to_string() } else { format!("{} {n}", words.join(" ")) };
    let article = |s: String| if s.starts_with(['a', 'e', 'i', 'o', 'u']) { format!("an {s}") } else { format!("a {s}") };
    match p {
        Primitive::Grasp => format!("grasp and lift {}", article(noun("object"))),
        Primitive::Place => format!("place the {} down", noun("object")),
        Primitive::Push => format!("push the {}", noun("object")),
        Primitive::Press => format!("press the {}", noun("button")),
        Primitive::Wipe => format!("wipe the {} back and forth", noun("surface")),
        Primitive::Open => format!("pull open the {}", noun("object")),
        Primitive::Rotate => format!("rotate the {}", noun("object")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_names_of_plain_colours() {
        assert_eq!(colour_name([220, 30, 30]), "red");
        assert_eq!(colour_name([30, 180, 40]), "green");
        assert_eq!(colour_name([30, 60, 200]), "blue");
        assert_eq!(colour_name([240, 220, 40]), "yellow");
        assert_eq!(colour_name([245, 245, 245]), "white");
        assert_eq!(colour_name([120, 120, 125]), "grey");
        assert_eq!(colour_name([10, 10, 10]), "black");
        assert_eq!(colour_name([110, 60, 20]), "brown");
    }

    #[test]
    fn reversals_need_legs_longer_than_the_hysteresis() {
        let wave: Vec<f32> = (0..200).map(|i| 0.06 * (i as f32 * 0.1).sin()).collect(); // ~3 periods
        assert!(reversals(&wave, 0.03) >= 5, "{}", reversals(&wave, 0.03));
        let tremor: Vec<f32> = (0..200).map(|i| 0.01 * (i as f32 * 0.5).sin()).collect();
        assert_eq!(reversals(&tremor, 0.03), 0);
        let ramp: Vec<f32> = (0..100).map(|i| i as f32 * 0.003).collect();
        assert_eq!(reversals(&ramp, 0.03), 0);
    }

    /// A right hand's 21 joints from its wrist, finger direction `fwd` and the side its palm faces
    /// (`palm`), with the four fingers curled by `curl` (0 straight, 1 a fist) and the thumb from
    /// alongside the index (0) to across the palm (1). Proportions of an adult hand.
    fn hand(wrist: V3, fwd: V3, palm: V3, curl: [f32; 4], across: f32) -> [V3; 21] {
        let y = unit(fwd);
        let z = unit(sub(palm, [y[0] * dot(palm, y), y[1] * dot(palm, y), y[2] * dot(palm, y)]));
        let x = cross(y, z);
        let at = |l: V3| [wrist[0] + x[0] * l[0] + y[0] * l[1] + z[0] * l[2], wrist[1] + x[1] * l[0] + y[1] * l[1] + z[1] * l[2], wrist[2] + x[2] * l[0] + y[2] * l[1] + z[2] * l[2]];
        let mut j = [[0.0f32; 3]; 21];
        j[0] = wrist;
        let mcp = [[0.025, 0.088], [0.003, 0.091], [-0.017, 0.085], [-0.034, 0.076]];
        let bones = [[0.041, 0.024, 0.021], [0.046, 0.028, 0.022], [0.042, 0.027, 0.021], [0.033, 0.019, 0.019]];
        for f in 0..4 {
            let mut p = [mcp[f][0], mcp[f][1], 0.0];
            j[5 + 4 * f] = at(p);
            let mut a = 0.0f32;
            for (k, flex) in [1.3f32, 1.6, 1.1].iter().enumerate() {
                a += flex * curl[f];
                p = [p[0], p[1] + bones[f][k] * a.cos(), p[2] + bones[f][k] * a.sin()];
                j[6 + 4 * f + k] = at(p);
            }
        }
        let d = unit([0.45 + (-0.7 - 0.45) * across, 0.85 + (0.5 - 0.85) * across, 0.25 + (0.5 - 0.25) * across]);
        let mut p = [0.021, 0.027, 0.006];
        j[1] = at(p);
        for (k, len) in [0.044f32, 0.032, 0.027].iter().enumerate() {
            p = [p[0] + d[0] * len, p[1] + d[1] * len, p[2] + d[2] * len];
            j[2 + k] = at(p);
        }
        j
    }

    /// A key of a synthetic clip: its duration from the previous key (s) and the hand there.
    #[derive(Clone, Copy)]
    struct Key {
        after_s: f32,
        wrist: V3,
        fwd: V3,
        palm: V3,
        curl: [f32; 4],
        across: f32,
    }

    /// The clip through `keys` at 15 fps (eased between keys), with 3 mm of per-joint noise.
    fn clip(keys: &[Key]) -> Vec<[V3; 21]> {
        let mut seed = 0x2545_F491_4F6C_DD1Du64;
        let mut noise = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
        };
        let lerp = |a: V3, b: V3, s: f32| [a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * s, a[2] + (b[2] - a[2]) * s];
        let mut out = Vec::new();
        for w in keys.windows(2) {
            let (a, b) = (&w[0], &w[1]);
            let steps = (b.after_s * 15.0).round().max(1.0) as usize;
            for i in 0..steps {
                let s = i as f32 / steps as f32;
                let s = s * s * (3.0 - 2.0 * s);
                let curl = std::array::from_fn(|f| a.curl[f] + (b.curl[f] - a.curl[f]) * s);
                let mut j = hand(lerp(a.wrist, b.wrist, s), lerp(a.fwd, b.fwd, s), lerp(a.palm, b.palm, s), curl, a.across + (b.across - a.across) * s);
                for p in j.iter_mut() {
                    for c in p.iter_mut() {
                        *c += 0.003 * noise();
                    }
                }
                out.push(j);
            }
        }
        out
    }

    const UP: V3 = [0.0, 0.0, 1.0];
    const OPEN: [f32; 4] = [0.1; 4];
    const POINT: [f32; 4] = [0.0, 1.0, 1.0, 1.0];

    /// Reaching forward (+x) and down to a switch at the origin with the index pointing, pressing
    /// it for `dwell_s`, lifting off, relaxing the hand where it paused, and leaving; the hand
    /// points from `point_from_s` before the contact (the whole approach when that is longer).
    fn press(approach_s: f32, point_from_s: f32, dwell_s: f32, leave_s: f32) -> Vec<[V3; 21]> {
        let (fwd, palm) = ([1.0, 0.0, -0.6], [0.0, 0.0, -1.0]);
        let contact = [-0.16, 0.0, 0.09];
        let above = |h: f32, back: f32| [contact[0] - back, contact[1], contact[2] + h];
        let posture = |pointing: bool| if pointing { (POINT, 1.0) } else { (OPEN, 0.0) };
        let key = |after_s: f32, wrist: V3, (curl, across): ([f32; 4], f32)| Key { after_s, wrist, fwd, palm, curl, across };
        let far = approach_s - point_from_s.min(approach_s);
        let mut keys = vec![key(0.0, above(0.25, 0.2), posture(point_from_s >= approach_s))];
        if far > 0.0 {
            keys.push(key(far, above(0.05, 0.03), posture(false)));
        }
        keys.extend([
            key(approach_s - far, contact, posture(true)),
            key(dwell_s, [contact[0], contact[1], contact[2] - 0.01], posture(true)),
            key(0.3, above(0.03, 0.0), posture(true)),
            key(0.5, above(0.035, 0.0), posture(false)),
            key(leave_s, above(0.25, 0.2), posture(false)),
        ]);
        clip(&keys)
    }

    #[test]
    fn a_pointing_hand_relaxing_after_a_press_is_no_grip() {
        let j = press(1.0, 1.0, 0.5, 0.8);
        let f = features(&j, UP);
        // The thumb coming back alongside the index closes the aperture while the hand is still,
        // as a grip would…
        assert!(f.aperture_max - f.aperture_end >= GRIP_CHANGE_M.max(GRIP_CHANGE_FRAC * f.aperture_max), "{f:?}");
        assert!(f.speed_at_close <= STILL_FRAC, "{f:?}");
        // …but the fingers straighten instead of curling round anything.
        assert!(f.curl_at_close < -GRIP_STRAIGHTEN_MAX, "{f:?}");
        assert_eq!(f.close_frame, None);
        assert_eq!(classify(&f), Primitive::Press, "{f:?}");
    }

    #[test]
    fn a_grip_curls_the_fingers_as_the_aperture_closes() {
        // Power grasp from above: open hand down to the object, fingers and thumb close, lift.
        let (fwd, palm) = ([1.0, 0.0, -0.3], [0.0, 0.0, -1.0]);
        let key = |after_s: f32, wrist: V3, curl: [f32; 4], across: f32| Key { after_s, wrist, fwd, palm, curl, across };
        let j = clip(&[
            key(0.0, [-0.3, 0.1, 0.3], OPEN, 0.0),
            key(1.0, [-0.1, 0.0, 0.12], OPEN, 0.0),
            key(0.4, [-0.1, 0.0, 0.12], [0.55; 4], 0.45),
            key(0.8, [-0.15, 0.0, 0.27], [0.55; 4], 0.45),
        ]);
        let f = features(&j, UP);
        assert!(f.curl_at_close > 0.1, "{f:?}");
        assert!(f.close_frame.is_some(), "{f:?}");
        assert_eq!(classify(&f), Primitive::Grasp, "{f:?}");
    }

    #[test]
    fn pointing_is_judged_where_the_hand_dwells() {
        // A relaxed hand for most of the clip, pointing only for the last bit of the approach and
        // at the switch: over the whole clip the other fingers are mostly straight.
        let j = press(1.6, 0.3, 0.8, 1.6);
        let clip_wide = median(j.iter().map(|j| (extension(j, 9) + extension(j, 13) + extension(j, 17)) / 3.0).collect());
        assert!(clip_wide > 0.75, "{clip_wide}");
        let f = features(&j, UP);
        assert!(f.index_extension >= 0.9 && f.others_extension <= 0.75, "{f:?}");
        assert_eq!(classify(&f), Primitive::Press, "{f:?}");
    }

    #[test]
    fn back_and_forth_counts_along_the_palm_not_along_its_normal() {
        // Wiping: the open hand flat on the table, strokes along y.
        let (fwd, down) = ([1.0, 0.0, -0.1], [0.0, 0.0, -1.0]);
        let key = |after_s: f32, wrist: V3, fwd: V3, palm: V3| Key { after_s, wrist, fwd, palm, curl: OPEN, across: 0.0 };
        let mut keys = vec![key(0.0, [-0.3, 0.0, 0.3], fwd, down), key(0.8, [-0.1, 0.0, 0.03], fwd, down)];
        for (i, y) in [0.08f32, -0.08, 0.08, -0.08].iter().enumerate() {
            keys.push(key(0.5, [-0.1 + 0.01 * i as f32, *y, 0.03], fwd, down));
        }
        keys.push(key(0.8, [-0.3, 0.0, 0.3], fwd, down));
        let wipe = features(&clip(&keys), UP);
        assert!(wipe.reversals >= WIPE_TURNS, "{wipe:?}");
        assert_eq!(classify(&wipe), Primitive::Wipe, "{wipe:?}");

        // Pushing an upright door shut (palm facing +x): up into view, push, draw back, push
        // again, draw back and leave — three turns along x, the palm's normal, none along it.
        let (up_fwd, facing) = ([0.0, 0.0, 1.0], [1.0, 0.0, 0.0]);
        let door = clip(&[
            key(0.0, [-0.2, 0.0, -0.1], up_fwd, facing),
            key(0.8, [0.0, 0.0, 0.05], up_fwd, facing),
            key(0.6, [0.12, 0.01, 0.05], up_fwd, facing),
            key(0.5, [0.04, 0.01, 0.05], up_fwd, facing),
            key(0.5, [0.14, 0.02, 0.05], up_fwd, facing),
            key(0.8, [-0.2, 0.02, -0.1], up_fwd, facing),
        ]);
        let along_x: Vec<f32> = door.iter().map(|j| [0, 5, 9, 13, 17].iter().map(|&k| j[k][0]).sum::<f32>() / 5.0).collect();
        assert!(reversals(&along_x, REVERSAL_M) >= 3, "{}", reversals(&along_x, REVERSAL_M));
        let push = features(&door, UP);
        assert!(push.reversals < WIPE_TURNS, "{push:?}");
        assert_eq!(classify(&push), Primitive::Push, "{push:?}");
    }

    #[test]
    fn swing_counts_only_while_the_held_object_rises() {
        // Grasp, lift straight up, then carry the object down to the hip, the hand turning to hang.
        let palm = [0.0, 0.0, -1.0];
        let key = |after_s: f32, wrist: V3, fwd: V3, curl: [f32; 4], across: f32| Key { after_s, wrist, fwd, palm, curl, across };
        let level = [1.0, 0.0, -0.3];
        let grasp = [
            key(0.0, [-0.3, 0.1, 0.3], level, OPEN, 0.0),
            key(1.0, [-0.1, 0.0, 0.12], level, OPEN, 0.0),
            key(0.4, [-0.1, 0.0, 0.12], level, [0.55; 4], 0.45),
            key(0.8, [-0.12, 0.0, 0.25], level, [0.55; 4], 0.45),
        ];
        let mut keys = grasp.into_iter().collect::<Vec<_>>();
        keys.push(key(1.0, [-0.3, 0.15, -0.1], [0.4, 0.0, -1.0], [0.55; 4], 0.45));
        let carried = features(&clip(&keys), UP);
        assert!(carried.close_frame.is_some(), "{carried:?}");
        assert!(carried.swing_after_close_deg < 25.0, "{carried:?}");
        assert!(carried.lift_after_close >= 0.1, "{carried:?}");
        assert_eq!(classify(&carried), Primitive::Grasp, "{carried:?}");

        // A lid swung open about a hinge 15 cm ahead of the hand: the hand rises along the arc,
        // turning with the lid.
        let hinge = [0.05, 0.0, 0.12];
        let mut keys = grasp.into_iter().take(3).collect::<Vec<_>>();
        for i in 1..=3 {
            let a = 0.4 * i as f32; // up to ~69°
            let arm = [-0.15 * a.cos(), 0.0, 0.15 * a.sin()];
            let fwd = [level[0] * a.cos() + level[2] * a.sin(), 0.0, level[2] * a.cos() - level[0] * a.sin()];
            let palm_turned = [-a.sin(), 0.0, -a.cos()];
            keys.push(Key { after_s: 0.4, wrist: [hinge[0] + arm[0], 0.0, hinge[2] + arm[2]], fwd, palm: palm_turned, curl: [0.55; 4], across: 0.45 });
        }
        let lid = features(&clip(&keys), UP);
        assert!(lid.swing_after_close_deg >= 40.0, "{lid:?}");
        assert_eq!(classify(&lid), Primitive::Open, "{lid:?}");
    }

    /// Hook the fingers under a lid's front edge, swing it up 69° about a hinge 15 cm ahead,
    /// then (with `release`) let go and draw the open hand back, as a person does.
    fn lid(release: bool) -> Vec<[V3; 21]> {
        let (level, down) = ([1.0, 0.0, -0.3], [0.0, 0.0, -1.0]);
        let hook = [0.45, 0.5, 0.6, 0.65];
        let mut keys = vec![
            Key { after_s: 0.0, wrist: [-0.3, 0.1, 0.3], fwd: level, palm: down, curl: OPEN, across: 0.0 },
            Key { after_s: 1.0, wrist: [-0.1, 0.0, 0.12], fwd: level, palm: down, curl: OPEN, across: 0.0 },
            Key { after_s: 0.4, wrist: [-0.1, 0.0, 0.12], fwd: level, palm: down, curl: hook, across: 0.45 },
        ];
        let hinge = [0.05, 0.0, 0.12];
        for i in 1..=3 {
            let a = 0.4 * i as f32;
            let fwd = [level[0] * a.cos() + level[2] * a.sin(), 0.0, level[2] * a.cos() - level[0] * a.sin()];
            keys.push(Key { after_s: 0.4, wrist: [hinge[0] - 0.15 * a.cos(), 0.0, hinge[2] + 0.15 * a.sin()], fwd, palm: [-a.sin(), 0.0, -a.cos()], curl: hook, across: 0.45 });
        }
        if release {
            let last = keys[keys.len() - 1];
            keys.push(Key { after_s: 0.4, curl: OPEN, across: 0.0, ..last });
            keys.push(Key { after_s: 0.6, wrist: [last.wrist[0] - 0.2, 0.05, last.wrist[2] - 0.05], curl: OPEN, across: 0.0, ..last });
        }
        clip(&keys)
    }

    #[test]
    fn a_grip_let_go_before_the_clip_ends_still_holds() {
        let held = features(&lid(false), UP);
        assert_eq!(classify(&held), Primitive::Open, "{held:?}");
        // Let go: the aperture ends as wide as it started, yet the hold in between is a grip.
        let f = features(&lid(true), UP);
        assert!(f.aperture_end >= f.aperture_max - GRIP_CHANGE_M, "{f:?}");
        assert!(f.close_frame.is_some() && f.curl_at_close >= GRIP_CURL_MIN, "{f:?}");
        assert!(f.swing_after_close_deg >= 40.0 && f.lift_after_close >= 0.05, "{f:?}");
        assert_eq!(classify(&f), Primitive::Open, "{f:?}");
    }

    #[test]
    fn longest_run_of_still_frames() {
        assert_eq!(longest_run(&[true, false, true, true, false, true]), 2..4);
        assert_eq!(longest_run(&[false, true, true, true]), 1..4);
        assert_eq!(longest_run(&[false, false]), 0..0);
    }

    #[test]
    fn captions_read_naturally() {
        let none = Appearance::default();
        assert_eq!(caption(Primitive::Grasp, &none), "grasp and lift an object");
        let table = Appearance { colour: Some("white"), size: None, surface: true };
        assert_eq!(caption(Primitive::Wipe, &table), "wipe the white surface back and forth");
        assert_eq!(caption(Primitive::Press, &Appearance { colour: Some("orange"), size: Some("small"), surface: false }), "press the small orange button");
        assert!(Primitive::ALL.iter().all(|p| Primitive::parse(p.as_str()) == Some(*p)));
    }
}

//! Body (BVH, 120 fps) and face (ARKit, 60 fps) rendered from a [`Plan`]; the rules
//! are listed in the [`super`] module doc and their constants live in [`SynthRules`].

use super::plan::{Handedness, Plan};
use super::rng::Rng;
use super::{GestureTiming, SynthRules};
use unigesture_face::{FaceAnim, ARKIT_51};
use unigesture_motion::rotation::{axis_rotation, euler_to_mat, mat_mul, mat_to_euler_near};
use unigesture_motion::{beat_bvh, Bvh, EulerOrder};

/// Causal pulse `h(τ) = (τ/tp)²·e^(2(1−τ/tp))` for `τ ≥ 0` (peak 1 at `τ = tp`, zero
/// value and slope at `τ = 0`, so brow raises and reactive strokes start smoothly), else 0.
#[inline]
pub fn pulse(tau: f64, tp: f64) -> f64 {
    if tau < 0.0 || tau > 8.0 * tp {
        0.0
    } else {
        let u = tau / tp;
        u * u * (2.0 * (1.0 - u)).exp()
    }
}

/// Beat-gesture profile around its apex at `τ = 0` (module doc of [`super`]): a raised-cosine
/// stroke over `rise` ending at `−hold/2`, a post-stroke hold at 1 until `+hold/2`, a
/// raised-cosine retraction over `fall`; 0 outside `[−hold/2 − rise, hold/2 + fall]`.
/// Continuous with a continuous first derivative; the speed is 0 throughout the hold, so
/// the kinematic apex (the velocity minimum, the motion beat) is the hold's centre.
#[inline]
pub fn stroke(tau: f64, rise: f64, hold: f64, fall: f64) -> f64 {
    use std::f64::consts::PI;
    let a = tau + 0.5 * hold;
    let b = tau - 0.5 * hold;
    if a < -rise || b > fall {
        0.0
    } else if a < 0.0 {
        0.5 + 0.5 * (PI * a / rise).cos()
    } else if b <= 0.0 {
        1.0
    } else {
        0.5 + 0.5 * (PI * b / fall).cos()
    }
}

/// Time-varying drives shared by face and body, evaluated at `t`.
struct Drives<'a> {
    plan: &'a Plan,
    rules: &'a SynthRules,
}

impl Drives<'_> {
    /// Σ over syllables of (envelope, envelope·openness, lip shapes) at `t`.
    fn mouth(&self, t: f64) -> (f32, f32, [f32; 3], f32) {
        let mut env = 0.0;
        let mut open = 0.0;
        let mut lips = [0.0f32; 3];
        let mut close = 0.0f32;
        for s in self.window(t, 0.5) {
            let e = s.envelope(t, self.rules);
            if e > 0.0 {
                env += e;
                open += e * s.vowel.openness();
                let shape = e / s.gain;
                let (f, p, st) = s.vowel.lips();
                lips[0] += shape * f;
                lips[1] += shape * p;
                lips[2] += shape * st;
            }
            if s.consonant.labial() && t >= s.onset && t < s.vowel_start {
                close = 1.0;
            }
        }
        (env, open, lips, close)
    }

    /// Σ stressed-syllable pulses (weighted by the syllable's gain normalised by the
    /// stress gain) with peak time `tp`, triggered at each stressed vowel's start.
    fn stress(&self, t: f64, tp: f64) -> f64 {
        self.stress_kernel(t, 0.0, 8.0 * tp, |x| pulse(x, tp))
    }

    /// Σ stressed-syllable kernels `k(t − vowel_start)` (weighted as [`Self::stress`]),
    /// `k` zero outside `[−ahead, back]`: `ahead > 0` lets a kernel start before its vowel.
    fn stress_kernel(&self, t: f64, ahead: f64, back: f64, k: impl Fn(f64) -> f64) -> f64 {
        self.window(t + ahead, back + ahead)
            .filter(|s| s.stressed)
            .map(|s| (s.gain / self.rules.stress_gain) as f64 * k(t - s.vowel_start))
            .sum()
    }

    /// Syllables whose vowel started in `(t - back, t]` or that are still sounding.
    fn window(&self, t: f64, back: f64) -> impl Iterator<Item = &super::plan::Syllable> {
        let syl = &self.plan.syllables;
        let lo = syl.partition_point(|s| s.vowel_end + self.rules.release_s < t - back);
        let hi = syl.partition_point(|s| s.onset <= t);
        syl[lo..hi.max(lo)].iter()
    }
}

/// One-pole low-pass coefficient for time constant `tau` at step `dt` (causal).
fn alpha(dt: f64, tau: f64) -> f32 {
    (1.0 - (-dt / tau).exp()) as f32
}

/// The face: `frames = round(seconds · face_fps)` frames of the 51 ARKit weights.
pub fn render_face(plan: &Plan, rules: &SynthRules, rng: &mut Rng) -> FaceAnim {
    let fps = rules.face_fps;
    let n = (plan.seconds * fps).round() as usize;
    let mut anim = FaceAnim::zeros(&ARKIT_51, n, fps);
    let idx = |name: &str| anim.index_of(name).expect("ARKit name");
    let [jaw, close, funnel, pucker, st_l, st_r, sm_l, sm_r, blink_l, blink_r] = [
        "jawOpen",
        "mouthClose",
        "mouthFunnel",
        "mouthPucker",
        "mouthStretchLeft",
        "mouthStretchRight",
        "mouthSmileLeft",
        "mouthSmileRight",
        "eyeBlinkLeft",
        "eyeBlinkRight",
    ]
    .map(idx);
    let [inner, outer_l, outer_r, down_l, down_r, sneer_l, sneer_r, low_l, low_r, up_l, up_r, cheek_l, cheek_r] = [
        "browInnerUp",
        "browOuterUpLeft",
        "browOuterUpRight",
        "browDownLeft",
        "browDownRight",
        "noseSneerLeft",
        "noseSneerRight",
        "mouthLowerDownLeft",
        "mouthLowerDownRight",
        "mouthUpperUpLeft",
        "mouthUpperUpRight",
        "cheekSquintLeft",
        "cheekSquintRight",
    ]
    .map(idx);
    let w = anim.width();
    let d = Drives { plan, rules };
    let dt = 1.0 / fps;
    let a_jaw = alpha(dt, rules.jaw_tau_s);
    let a_lips = alpha(dt, rules.lips_tau_s);
    // Blinks: a Poisson process, each a triangle closing in 1/3 and opening in 2/3 of blink_s.
    let mut blinks = Vec::new();
    let mut tb = -rules.blink_rate_hz.recip() * rng.uniform().max(1e-6).ln();
    while tb < plan.seconds {
        blinks.push(tb);
        tb += rules.blink_refractory_s - rules.blink_rate_hz.recip() * rng.uniform().max(1e-6).ln();
    }
    let style = plan.style;
    let contempt = plan.emotion == crate::Emotion::Contempt;
    let mut state = vec![0.0f32; w];
    let mut noise = vec![0.0f32; w];
    let a_noise = alpha(dt, 0.25);
    for f in 0..n {
        let t = f as f64 * dt;
        let (env, open, lips, closed) = d.mouth(t);
        let mut target = vec![0.0f32; w];
        target[jaw] = (rules.jaw_gain * open).min(1.0);
        target[close] = 0.7 * closed;
        target[funnel] = lips[0].min(1.0) * 0.8;
        target[pucker] = lips[1].min(1.0) * 0.8;
        target[st_l] = lips[2].min(1.0) * 0.5;
        target[st_r] = target[st_l];
        let happy = if plan.emotion == crate::Emotion::Happiness { 0.15 * env.min(1.0) } else { 0.0 };
        target[sm_l] = style.smile + happy;
        target[sm_r] = if contempt { 0.02 } else { style.smile + happy };
        target[cheek_l] = 0.5 * target[sm_l];
        target[cheek_r] = 0.5 * target[sm_r];
        let brow = rules.brow_gain * d.stress(t, rules.brow_tp_s) as f32;
        target[inner] = style.brow_up + brow;
        target[outer_l] = 0.6 * style.brow_up + 0.8 * brow;
        target[outer_r] = target[outer_l];
        target[down_l] = style.brow_down;
        target[down_r] = style.brow_down;
        target[sneer_l] = style.sneer;
        target[sneer_r] = style.sneer;
        let blink = blinks
            .iter()
            .map(|&b| {
                let u = (t - b) / rules.blink_s;
                if !(0.0..1.0).contains(&u) {
                    0.0
                } else if u < 1.0 / 3.0 {
                    3.0 * u
                } else {
                    1.5 * (1.0 - u)
                }
            })
            .fold(0.0, f64::max) as f32;
        let out = anim.weights[f * w..(f + 1) * w].as_mut();
        for k in 0..w {
            let a = if k == jaw { a_jaw } else { a_lips };
            state[k] += a * (target[k] - state[k]);
            noise[k] += a_noise * (rng.normal() as f32 - noise[k]);
            out[k] = state[k] + rules.face_noise * noise[k];
        }
        out[low_l] = 0.4 * state[jaw] + rules.face_noise * noise[low_l];
        out[low_r] = 0.4 * state[jaw] + rules.face_noise * noise[low_r];
        out[up_l] = 0.12 * state[jaw] + rules.face_noise * noise[up_l];
        out[up_r] = 0.12 * state[jaw] + rules.face_noise * noise[up_r];
        out[blink_l] = blink + rules.face_noise * noise[blink_l];
        out[blink_r] = blink + rules.face_noise * noise[blink_r];
        for v in out.iter_mut() {
            *v = v.clamp(0.0, 1.0);
        }
    }
    anim
}

/// A rotation added to one joint, in its parent's frame: `R' = R_axis(deg·drive)·R`.
#[derive(Debug, Clone, Copy)]
struct Push {
    joint: usize,
    axis: usize,
    deg: f64,
}

/// The body: BEAT skeleton, `round(seconds · body_fps)` frames, standing pose plus
/// the drives of the module doc.
pub fn render_body(plan: &Plan, rules: &SynthRules, rng: &mut Rng) -> Bvh {
    let mut bvh = beat_bvh();
    let nch = bvh.num_channels();
    let base: Vec<f64> = bvh.frame(1).to_vec();
    let fps = rules.body_fps;
    let n = (plan.seconds * fps).round() as usize;
    let dt = 1.0 / fps;
    let j = |name: &str| bvh.joint_index(name).expect("BEAT joint");
    let offsets = bvh.channel_offsets();
    let (voice, manner) = (plan.voice, plan.manner);
    let (wr, wl) = match manner.hand {
        Handedness::Right => (1.0, rules.off_hand),
        Handedness::Left => (rules.off_hand, 1.0),
        Handedness::Both => (0.8, 0.8),
    };
    let amp = ((manner.arm_amp * plan.style.gesture) as f64).min(rules.max_gesture);
    // (joint, axis, degrees at drive 1, which drive)
    enum Src {
        StrokeR,
        StrokeL,
        Nod,
        Sway,
        Breath,
        Shift,
        Noise(usize),
    }
    let g = &rules.gesture;
    let mut pushes: Vec<(Push, Src)> = vec![
        (Push { joint: j("RightArm"), axis: g.shoulder_flex.0, deg: g.shoulder_flex.1 * wr * amp }, Src::StrokeR),
        (Push { joint: j("RightArm"), axis: g.shoulder_abd.0, deg: g.shoulder_abd.1 * wr * amp }, Src::StrokeR),
        (Push { joint: j("RightForeArm"), axis: g.elbow.0, deg: g.elbow.1 * wr * amp }, Src::StrokeR),
        (Push { joint: j("RightHand"), axis: g.wrist.0, deg: g.wrist.1 * wr * amp }, Src::StrokeR),
        (Push { joint: j("LeftArm"), axis: g.shoulder_flex.0, deg: g.shoulder_flex.2 * wl * amp }, Src::StrokeL),
        (Push { joint: j("LeftArm"), axis: g.shoulder_abd.0, deg: g.shoulder_abd.2 * wl * amp }, Src::StrokeL),
        (Push { joint: j("LeftForeArm"), axis: g.elbow.0, deg: g.elbow.2 * wl * amp }, Src::StrokeL),
        (Push { joint: j("LeftHand"), axis: g.wrist.0, deg: g.wrist.2 * wl * amp }, Src::StrokeL),
        (Push { joint: j("Head"), axis: 0, deg: rules.nod_deg * manner.nod_amp as f64 * (plan.style.gesture as f64).sqrt() }, Src::Nod),
        (Push { joint: j("Neck"), axis: 0, deg: 0.4 * rules.nod_deg * manner.nod_amp as f64 }, Src::Nod),
        (Push { joint: j("Spine"), axis: 2, deg: rules.sway_deg }, Src::Sway),
        (Push { joint: j("Spine1"), axis: 0, deg: rules.breath_deg }, Src::Breath),
        (Push { joint: j("Hips"), axis: 2, deg: rules.shift_tilt_deg }, Src::Shift),
        (Push { joint: j("Spine"), axis: 2, deg: -0.7 * rules.shift_tilt_deg }, Src::Shift),
    ];
    for (k, name) in ["Spine2", "Neck", "Head", "RightArm", "LeftArm", "RightForeArm", "LeftForeArm"].iter().enumerate() {
        for axis in 0..3 {
            pushes.push((Push { joint: j(name), axis, deg: rules.body_noise_deg }, Src::Noise(3 * k + axis)));
        }
    }
    let mut touched: Vec<usize> = pushes.iter().map(|p| p.0.joint).collect();
    touched.sort_unstable();
    touched.dedup();
    let base_rot: Vec<_> = touched
        .iter()
        .map(|&jt| {
            let o = offsets[jt] + if jt == 0 { 3 } else { 0 };
            let deg = [base[o], base[o + 1], base[o + 2]];
            (o, deg, euler_to_mat(EulerOrder::XYZ, deg))
        })
        .collect();
    let d = Drives { plan, rules };
    let tempo = voice.tempo as f64;
    let sway_phase = rng.range(0.0, std::f64::consts::TAU);
    let breath_phase = rng.range(0.0, std::f64::consts::TAU);
    let mut noise = [0.0f64; 21];
    let a_noise = alpha(dt, 0.4) as f64;
    let a_shift = alpha(dt, rules.shift_tau_s) as f64;
    let mut side = if rng.uniform() < 0.5 { 1.0 } else { -1.0 };
    let mut shift_state = 0.0f64;
    let mut next_phrase = 0usize;
    let mut motion = Vec::with_capacity(n * nch);
    // Euler angles are chosen nearest to the previous frame's, so curves never jump.
    let mut prev: Vec<[f64; 3]> = base_rot.iter().map(|b| b.1).collect();
    for f in 0..n {
        let t = f as f64 * dt;
        let (arm, nod) = match rules.gesture_timing {
            GestureTiming::Reactive => (d.stress(t, rules.stroke_tp_s / tempo), d.stress(t, rules.nod_tp_s / tempo)),
            GestureTiming::Synchronous => {
                let (r, h) = (rules.stroke_rise_s / tempo, rules.stroke_hold_s / tempo);
                let (nr, nh) = (rules.nod_rise_s / tempo, rules.nod_hold_s / tempo);
                (
                    d.stress_kernel(t, r + 0.5 * h, r + 0.5 * h, |x| stroke(x, r, h, r)),
                    d.stress_kernel(t, nr + 0.5 * nh, nr + 0.5 * nh, |x| stroke(x, nr, nh, nr)),
                )
            }
        };
        let arm = rules.stroke_sat * (arm / rules.stroke_sat).tanh();
        while next_phrase < plan.phrases.len() && plan.phrases[next_phrase].end <= t {
            if rng.uniform() < rules.shift_prob {
                side = -side;
            }
            next_phrase += 1;
        }
        shift_state += a_shift * (side - shift_state);
        for v in noise.iter_mut() {
            *v += a_noise * (rng.normal() - *v);
        }
        let drive = |s: &Src| match s {
            Src::StrokeR | Src::StrokeL => arm,
            Src::Nod => nod,
            Src::Sway => (std::f64::consts::TAU * rules.sway_hz * t + sway_phase).sin(),
            Src::Breath => (std::f64::consts::TAU * rules.breath_hz * t + breath_phase).sin(),
            Src::Shift => shift_state,
            Src::Noise(k) => noise[*k],
        };
        let mut row = base.clone();
        row[0] += rules.shift_cm * shift_state;
        for (ti, &jt) in touched.iter().enumerate() {
            let (o, _, m0) = base_rot[ti];
            let mut m = m0;
            for (p, src) in pushes.iter().filter(|p| p.0.joint == jt) {
                let r = axis_rotation(p.axis, (p.deg * drive(src)).to_radians());
                m = mat_mul(&r, &m);
            }
            let e = mat_to_euler_near(EulerOrder::XYZ, &m, prev[ti]);
            prev[ti] = e;
            row[o..o + 3].copy_from_slice(&e);
        }
        motion.extend_from_slice(&row);
    }
    bvh.frame_time = 1.0 / fps;
    bvh.frames = n;
    bvh.motion = motion;
    bvh
}

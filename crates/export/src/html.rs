//! A self-contained HTML viewer: one file, no network, the audio embedded.
//!
//! The page (template `viewer.html`, inline JavaScript, canvas 2D) draws the global joint
//! positions as a 3D stick figure under a perspective camera that orbits the clip's bounding-box
//! centre (drag) and zooms (wheel), a simple 2D face driven by jawOpen / eyeBlink / brow / smile
//! weights, and one bar per blendshape. The animation clock is `audio.currentTime` whenever the
//! page has audio (so picture and sound cannot drift), the wall clock otherwise; frame
//! `floor(t · fps)` is shown. Play/pause (button or space), a scrub slider, and the motion and
//! render frame rates are shown. `?t=SECONDS` opens the page paused at that time, `&play=1` starts playing from there
//! (used by the headless-browser test). The page writes its state into `#status` (`data-ok="1"` and
//! `ok frame=N t=T clock=audio|wall|paused` once drawn, `error: ...` on any script error or `console.error`).
//!
//! Data travels as JSON in a `<script type="application/json">` tag with the positions and face
//! weights as base64 of little-endian f32 (a third of the size of decimal text); the audio as a
//! base64 16-bit PCM WAV `data:` URL.

use base64::Engine;
use serde_json::json;

use unigesture_audio::{encode_wav, Waveform};

use crate::clip::Clip;
use crate::glb::head_joint;
use crate::ExportError;

const TEMPLATE: &str = include_str!("viewer.html");

fn b64_f32(v: impl IntoIterator<Item = f32>) -> String {
    let bytes: Vec<u8> = v.into_iter().flat_map(|x| x.to_le_bytes()).collect();
    base64::engine::general_purpose::STANDARD.encode(bytes)
}

fn escape_html(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// The viewer page for `clip` with optional `audio`, titled `title`.
pub fn html_bytes(clip: &Clip, audio: Option<&Waveform>, title: &str) -> Result<Vec<u8>, ExportError> {
    clip.validate()?;
    let face = clip
        .face
        .as_ref()
        .map(|f| json!({"fps": f.fps, "names": f.names, "frames": f.frames(), "weights": b64_f32(f.weights.iter().copied())}));
    let data = json!({
        "fps": clip.fps,
        "frames": clip.frames(),
        "joints": clip.joint_names,
        "parents": clip.parents.iter().map(|p| p.map_or(-1, |p| p as i64)).collect::<Vec<_>>(),
        "head": head_joint(&clip.joint_names),
        "units_per_meter": clip.units_per_meter,
        "positions": b64_f32(clip.positions.iter().flatten().copied()),
        "face": face,
        "end_parents": clip.end_site_parents,
        "end_positions": b64_f32(clip.end_site_positions.iter().flatten().copied()),
    });
    // "</" inside a <script> would end it; "<\/" is the same JSON string
    let data = serde_json::to_string(&data).expect("json of plain values").replace("</", "<\\/");
    let audio_tag = match audio {
        Some(a) => format!(
            "<audio id=\"ug-audio\" preload=\"auto\" src=\"data:audio/wav;base64,{}\"></audio>",
            base64::engine::general_purpose::STANDARD.encode(encode_wav(a, 16).map_err(|e| ExportError::invalid("audio", e))?)
        ),
        None => String::new(),
    };
    let page = TEMPLATE.replace("__TITLE__", &escape_html(title)).replace("__AUDIO__", &audio_tag).replace("__DATA__", &data);
    Ok(page.into_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixture::waving;

    #[test]
    fn page_is_self_contained_and_carries_the_data() {
        let samples: Vec<f32> = (0..16000).map(|i| (i as f32 * 0.05).sin() * 0.3).collect();
        let page = String::from_utf8(html_bytes(&waving(30, false), Some(&Waveform::new(samples, 16000)), "a <b> & c").unwrap()).unwrap();
        assert!(!page.contains("__DATA__") && !page.contains("__AUDIO__") && !page.contains("__TITLE__"));
        assert!(page.contains("a &lt;b&gt; &amp; c"));
        for bad in ["http://", "https://", "<script src", "<link"] {
            assert!(!page.contains(bad), "page refers to {bad}");
        }
        let start = page.find("id=\"ug-data\">").unwrap() + 13;
        let end = start + page[start..].find("</script>").unwrap();
        let d: serde_json::Value = serde_json::from_str(&page[start..end]).unwrap();
        assert_eq!(d["frames"], 30);
        let pos = base64::engine::general_purpose::STANDARD.decode(d["positions"].as_str().unwrap()).unwrap();
        assert_eq!(pos.len(), 30 * 9 * 3 * 4);
        let wav_b64 = page.split("data:audio/wav;base64,").nth(1).unwrap().split('"').next().unwrap();
        let wav = base64::engine::general_purpose::STANDARD.decode(wav_b64).unwrap();
        assert_eq!(&wav[..4], b"RIFF");
        assert_eq!(u32::from_le_bytes(wav[24..28].try_into().unwrap()), 16000, "sample rate");
        assert_eq!(wav.len(), 44 + 2 * 16000, "16-bit mono, one second");
    }
}

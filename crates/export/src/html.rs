//! A self-contained HTML viewer: one file, no network, the audio embedded; or the same viewer
//! in live mode, drawing frames as they arrive over a WebSocket.
//!
//! The page (template `viewer.html`, inline JavaScript, canvas 2D) draws the global joint
//! positions as a 3D stick figure under a perspective camera that orbits a bounding-box centre
//! (drag) and zooms (wheel), a simple 2D face driven by jawOpen / eyeBlink / brow / smile
//! weights, and one bar per blendshape. Both modes share that drawing code; they differ in where
//! a frame comes from.
//!
//! # Clip mode ([`html_bytes`])
//!
//! The camera orbits the clip's bounding-box centre. The animation clock is `audio.currentTime`
//! whenever the page has audio (so picture and sound cannot drift), the wall clock otherwise; frame
//! `floor(t · fps)` is shown. Play/pause (button or space), a scrub slider, and the motion and
//! render frame rates are shown. `?t=SECONDS` opens the page paused at that time, `&play=1` starts playing from there
//! (used by the headless-browser test). The page writes its state into `#status` (`data-ok="1"` and
//! `ok frame=N t=T clock=audio|wall|paused` once drawn, `error: ...` on any script error or `console.error`).
//!
//! Data travels as JSON in a `<script type="application/json">` tag with the positions and face
//! weights as base64 of little-endian f32 (a third of the size of decimal text); the audio as a
//! base64 16-bit PCM WAV `data:` URL.
//!
//! # Live mode ([`live_viewer_html`])
//!
//! The page carries no clip: it connects to the WebSocket URL it was written with, or to the one
//! in `?ws=ws://127.0.0.1:PORT` (so one written page serves any port), and draws the latest body
//! frame and the latest face frame it has received (nothing is interpolated or played ahead of
//! what arrived). It shows both frame numbers, the measured arrival rate of body frames (over the
//! last 30) and the connection state: `connecting`, `live` (socket open), `ended` (the stream said
//! `end`; the last frame stays and the page does not reconnect) or `disconnected` (closed without
//! `end`; it tries again every second). No audio, no play controls; orbit and zoom work.
//! `#status` has `data-ok="1"` from the first drawing on, `data-state` = the state, `data-frame` =
//! the body frame shown (-1: none), and the text
//! `ok live body=NB face=NF body_frame=B face_frame=F rate=R state=S` (NB, NF: frames received
//! since the last `hello`; B, F: the latest frame numbers, -1 before the first), or `error: ...`
//! on a script error or a message that breaks the protocol.
//!
//! The protocol: JSON text messages, one object per message, from the server:
//!
//! - `{"type":"hello","fps":30.0,"joints":[J names],"parents":[J ints, -1 for the root],
//!   "units_per_meter":100.0,"face_names":[51 ARKit names],"end_parents":[E joint indices, one per
//!   End Site],"rest_positions":[J·3 global rest positions, BVH units],"rest_end_positions":[E·3]}`:
//!   first on every connection; sets the skeleton, the face names, and the camera (the rest pose's
//!   bounding box widened by 30 % for the motion), and forgets earlier frames;
//! - `{"type":"face","frame":i,"t":seconds,"weights":[51 floats, face_names order]}`;
//! - `{"type":"body","frame":i,"t":seconds,"positions":[J·3 global joint positions],"end_positions":[E·3]}`;
//! - `{"type":"end","frames":N}`: the stream is complete.
//!
//! Face and body frames are independent streams (face frames usually arrive earlier); an array of
//! the wrong length, a frame before `hello` or an unknown `type` is an error on the page.

use base64::Engine;
use serde_json::json;

use unigesture_audio::{encode_wav, Waveform};

use crate::clip::Clip;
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
        "mode": "clip",
        "fps": clip.fps,
        "frames": clip.frames(),
        "joints": clip.joint_names,
        "parents": clip.parents.iter().map(|p| p.map_or(-1, |p| p as i64)).collect::<Vec<_>>(),
        "units_per_meter": clip.units_per_meter,
        "positions": b64_f32(clip.positions.iter().flatten().copied()),
        "face": face,
        "end_parents": clip.end_site_parents,
        "end_positions": b64_f32(clip.end_site_positions.iter().flatten().copied()),
    });
    let audio_tag = match audio {
        Some(a) => format!(
            "<audio id=\"ug-audio\" preload=\"auto\" src=\"data:audio/wav;base64,{}\"></audio>",
            base64::engine::general_purpose::STANDARD.encode(encode_wav(a, 16).map_err(|e| ExportError::encode("audio", e))?)
        ),
        None => String::new(),
    };
    Ok(page(title, &audio_tag, &data))
}

/// The live viewer page (module docs: the protocol): no clip, it connects to `ws_url` (a `ws://`
/// or `wss://` URL; `?ws=...` on the page's URL overrides it), titled `title`.
pub fn live_viewer_html(ws_url: &str, title: &str) -> Result<Vec<u8>, ExportError> {
    if !(ws_url.starts_with("ws://") || ws_url.starts_with("wss://")) || ws_url.chars().any(|c| c.is_whitespace() || c.is_control()) {
        return Err(ExportError::invalid("live viewer WebSocket URL", format!("expected ws://HOST:PORT or wss://..., got {ws_url:?}")));
    }
    Ok(page(title, "", &json!({"mode": "live", "ws_url": ws_url})))
}

/// The template filled in: `data` goes into the `ug-data` script tag, `audio_tag` (HTML) after `#status`.
fn page(title: &str, audio_tag: &str, data: &serde_json::Value) -> Vec<u8> {
    // "</" inside a <script> would end it; "<\/" is the same JSON string
    let data = serde_json::to_string(data).expect("json of plain values").replace("</", "<\\/");
    TEMPLATE.replace("__TITLE__", &escape_html(title)).replace("__AUDIO__", audio_tag).replace("__DATA__", &data).into_bytes()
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

    #[test]
    fn live_page_carries_the_url_and_no_clip() {
        let page = String::from_utf8(live_viewer_html("ws://127.0.0.1:8765/x?a=1&b=</script>", "live <x>").unwrap()).unwrap();
        assert!(!page.contains("__DATA__") && !page.contains("__AUDIO__") && !page.contains("__TITLE__"));
        assert!(page.contains("live &lt;x&gt;") && !page.contains("<audio"));
        let start = page.find("id=\"ug-data\">").unwrap() + 13;
        let end = start + page[start..].find("</script>").unwrap();
        let d: serde_json::Value = serde_json::from_str(&page[start..end]).unwrap();
        assert_eq!(d, json!({"mode": "live", "ws_url": "ws://127.0.0.1:8765/x?a=1&b=</script>"}));
        for bad in ["http://127.0.0.1:1", "127.0.0.1:1", "", "ws://a b"] {
            let e = live_viewer_html(bad, "t").unwrap_err().to_string();
            assert!(e.contains("WebSocket URL"), "{bad:?}: {e}");
        }
    }
}

// The model runs here, off the page's thread: the page stays responsive while it works.
// In: {bytes, name, style, seed, steps (0: the model's own sampler)} (a file, decoded by unigesture's own decoders), or
// {samples, rate, ...} (audio the page decoded with the browser's decoders).
// Out: ready / progress / done (the files, the compute seconds, the module's memory in bytes) /
// undecodable (the page should decode it) / error.
import init, { Animator } from "./unigesture_web.js";

let animator = null, wasm = null;
const ready = init()
  .then((exports) => { wasm = exports; animator = new Animator(); postMessage({ type: "ready", styles: animator.styles(), sampler: animator.default_sampler() }); })
  .catch((e) => postMessage({ type: "error", message: "loading the model failed: " + e }));

onmessage = async (ev) => {
  await ready;
  if (!animator) return;
  const m = ev.data;
  const progress = (done, total) => postMessage({ type: "progress", done, total });
  const t0 = performance.now();
  try {
    const r = m.bytes
      ? animator.animate_file(new Uint8Array(m.bytes), m.name, m.style, BigInt(m.seed), m.steps, progress)
      : animator.animate(m.samples, m.rate, m.style, BigInt(m.seed), m.steps, progress);
    const out = { type: "done", frames: r.frames, fps: r.fps, seconds: (performance.now() - t0) / 1000,
      bvh: r.bvh, face_json: r.face_json, arkit_csv: r.arkit_csv, viewer_html: r.viewer_html, glb: r.glb,
      memory_bytes: wasm.memory.buffer.byteLength };
    r.free();
    postMessage(out, [out.glb.buffer]);
  } catch (e) {
    const message = String(e.message || e);
    postMessage(m.bytes && message.startsWith("unsupported:") ? { type: "undecodable", message } : { type: "error", message });
  }
};

#!/usr/bin/env python3
"""PyTorch twin of unigesture's body denoiser (crates/models/src/body.rs, attention.rs) for the
speed comparison printed by `cargo bench -p unigesture-train --bench body_denoiser`.

Same layers, widths and data flow as the Rust network (paper preset): timestep MLP, style /
seed / pose / audio linears, fuse 576 -> 256, cross-local attention (q = k = v = rotary(x),
causal window 6 with one window of look-back, dense masked product), Z token, 8 global layers
(Transformer-XL relative attention with u/v biases and memory, or the reference's rotary input +
nn.TransformerEncoder), output linear. Training step: the memory pass on the previous window
(no_grad, t = 0), q_sample, forward, smooth-L1 loss, backward, AdamW.

Prints lines `RESULT <name> median_ms=<x> min_ms=<y>`; run with a Python that has torch
(`$TORCH_PYTHON` or `python3`, as the bench does).

Weights: `load_unigesture(dir)` builds the twin of a `BodyDenoiser` checkpoint folder (written
by `BodyDenoiser::save`: `config.json` + `model.safetensors`) with its weights, and
`save_unigesture(model, dir)` writes the twin's weights and config in that layout, so that
`BodyDenoiser::load` reads them (burn's names; a Linear's weight is stored `[in, out]`, the
transpose of torch's; LayerNorm `gamma`/`beta`; the rotary kind's attention projections are
`q`, `kv` = [k; v] and `o`, torch's `in_proj` = [q; k; v] and `out_proj`).

`python3 scripts/torch_body_twin.py parity-fixture DIR` writes the parity fixture of
crates/models/tests/torch_twin.rs into DIR: for a small config of each global-attention kind,
random weights (every parameter perturbed, so no norm gain or bias sits at its initial value)
saved as the checkpoint folder `{kind}/`, and `{kind}_io.safetensors` with the inputs
(noisy motion, timesteps, seed, style, audio, condition masks) and the twin's outputs: the
forward without memory and, for Transformer-XL, the memory of a previous segment (clean motion
at t = 0) and the forward with that memory.
"""
import json
import math
import os
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F


def rotary_tables(n, dim, offset=0):
    inv = 1.0 / (10000 ** (torch.arange(0, dim, 2).float() / dim))
    ang = torch.arange(offset, offset + n).float()[:, None] * inv[None]
    ang = torch.cat([ang, ang], -1)
    return ang.cos(), ang.sin()


def rotary(x, cos, sin):
    h = x.shape[-1] // 2
    rot = torch.cat([-x[..., h:], x[..., :h]], -1)
    return x * cos + rot * sin


def heads(x, h):
    b, t, c = x.shape
    return x.view(b, t, h, c // h).transpose(1, 2)


def merge(x):
    b, h, t, e = x.shape
    return x.transpose(1, 2).reshape(b, t, h * e)


def local_bias(t, w):
    i = torch.arange(t)[:, None]
    j = torch.arange(t)[None]
    lo = ((i // w) - 1).clamp(min=0) * w
    return torch.where((j > i) | (j < lo), torch.tensor(-1e9), torch.tensor(0.0))


def rel_enc(q, k, d):
    dist = (k - 1 - torch.arange(k + q)).float()[:, None]
    f = 10000 ** (-(torch.arange(0, d, 2).float()) / d)
    return torch.cat([(dist * f).sin(), (dist * f).cos()], -1)


def rel_shift(full, k):
    b, h, q, l = full.shape
    return full.reshape(b, h, q * l)[:, :, q - 1:q - 1 + q * (l - 1)].reshape(b, h, q, l - 1)[..., :k]


class XlLayer(nn.Module):
    def __init__(s, c=256, h=8, e=32, ff=1024, p=0.1):
        super().__init__()
        s.h, s.e = h, e
        s.q = nn.Linear(c, h * e, bias=False)
        s.kv = nn.Linear(c, 2 * h * e, bias=False)
        s.o = nn.Linear(h * e, c, bias=False)
        s.r = nn.Linear(c, h * e, bias=False)
        s.u = nn.Parameter(torch.randn(h, e) * 0.02)
        s.v = nn.Parameter(torch.randn(h, e) * 0.02)
        s.norm1, s.norm2 = nn.LayerNorm(c), nn.LayerNorm(c)
        s.ff1, s.ff2 = nn.Linear(c, ff), nn.Linear(ff, c)
        s.drop = nn.Dropout(p)

    def forward(s, x, mem, rel):
        keys = x if mem is None else torch.cat([mem, x], 1)
        k_len = keys.shape[1]
        q = heads(s.q(x), s.h)
        k, v = s.kv(keys).chunk(2, -1)
        k, v = heads(k, s.h), heads(v, s.h)
        rk = s.r(rel).view(1, -1, s.h, s.e).transpose(1, 2)
        ac = (q + s.u[None, :, None]) @ k.transpose(2, 3)
        bd = rel_shift((q + s.v[None, :, None]) @ rk.transpose(2, 3), k_len)
        w = s.drop(torch.softmax((ac + bd) / math.sqrt(s.e), -1))
        x = s.norm1(x + s.drop(s.o(merge(w @ v))))
        return s.norm2(x + s.drop(s.ff2(s.drop(F.gelu(s.ff1(x))))))


class Denoiser(nn.Module):
    def __init__(s, kind, pose=453, audio=1024, styles=30, n_seed=24, c=256, sd=64, ad=64, h=8, e=32,
                 layers=8, ff=1024, p=0.1, window=6, mem_len=144):
        super().__init__()
        s.kw = dict(pose=pose, audio=audio, styles=styles, n_seed=n_seed, c=c, sd=sd, ad=ad, h=h, e=e, layers=layers,
                    ff=ff, p=p, window=window, mem_len=mem_len)
        s.kind, s.c, s.h, s.e, s.window, s.mem_len, s.n_seed = kind, c, h, e, window, mem_len, n_seed
        s.t1, s.t2 = nn.Linear(c, c), nn.Linear(c, c)
        s.style = nn.Linear(styles, sd)
        s.seed = nn.Linear(n_seed * pose, c - sd)
        s.pose = nn.Linear(pose, c)
        s.audio = nn.Linear(audio, ad)
        s.fuse = nn.Linear(2 * c + ad, c)
        s.local_drop = nn.Dropout(p)
        if kind == "xl":
            s.layers = nn.ModuleList([XlLayer(c, h, e, ff, p) for _ in range(layers)])
        else:
            layer = nn.TransformerEncoderLayer(c, h, ff, p, activation="gelu", batch_first=True)
            s.enc = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        s.out = nn.Linear(c, pose)

    def temb(s, t):
        k = torch.arange(0, s.c, 2).float()
        a = t.float()[:, None] * torch.exp(-k * math.log(10000) / s.c)[None]
        return torch.stack([a.sin(), a.cos()], -1).reshape(len(t), s.c)

    def trunk(s, x, t, seed, style, audio, keep_seed, keep_style, memory=None, memory_only=False):
        b, n, _ = x.shape
        z = torch.cat([s.style(style) * keep_style, s.seed(seed.reshape(b, -1) * keep_seed)], 1)
        z = z + s.t2(F.silu(s.t1(s.temb(t))))
        hdn = s.fuse(torch.cat([z[:, None].expand(b, n, s.c), s.pose(x), s.audio(audio)], -1))
        cos, sin = rotary_tables(n, s.e)
        xr = rotary(heads(hdn, s.h), cos, sin)
        sc = xr @ xr.transpose(2, 3) / math.sqrt(s.e) + local_bias(n, s.window)
        hdn = merge(s.local_drop(torch.softmax(sc, -1)) @ xr)
        seq = torch.cat([z[:, None], hdn], 1)
        inputs = []
        if s.kind == "xl":
            m = 0 if memory is None else memory[0].shape[1]
            rel = rel_enc(n + 1, m + n + 1, s.c)
            run = s.layers[:-1] if memory_only else s.layers
            for i, layer in enumerate(run):
                inputs.append(seq)
                seq = layer(seq, None if memory is None else memory[i], rel)
            if memory_only:
                inputs.append(seq)
                # per layer: [old memory ; this segment's frames] (Z token dropped), last mem_len
                frames = [h[:, 1:] if memory is None else torch.cat([memory[i], h[:, 1:]], 1)
                          for i, h in enumerate(inputs)]
                return None, [f[:, -s.mem_len:].detach() for f in frames]
        else:
            cos, sin = rotary_tables(n + 1, s.e)
            seq = s.enc(merge(rotary(heads(seq, s.h), cos, sin)))
        return s.out(seq[:, 1:]), inputs

    def forward(s, *a, **k):
        return s.trunk(*a, **k)[0]


def _linears(model):
    """(burn name, torch Linear) of every Linear outside the global layers."""
    names = ["time_mlp1", "time_mlp2", "style", "seed", "pose", "audio", "fuse", "out"]
    mods = [model.t1, model.t2, model.style, model.seed, model.pose, model.audio, model.fuse, model.out]
    return list(zip(names, mods))


def _layer_tensors(model):
    """burn name -> (torch tensor, transposed) for every global-layer parameter."""
    out = {}
    if model.kind == "xl":
        for i, l in enumerate(model.layers):
            p = f"layers.{i}."
            for n, lin in [("q", l.q), ("kv", l.kv), ("o", l.o), ("r", l.r), ("ff1", l.ff1), ("ff2", l.ff2)]:
                out[p + n + ".weight"] = (lin.weight, True)
                if lin.bias is not None:
                    out[p + n + ".bias"] = (lin.bias, False)
            out[p + "u"], out[p + "v"] = (l.u, False), (l.v, False)
            for n, ln in [("norm1", l.norm1), ("norm2", l.norm2)]:
                out[p + n + ".gamma"], out[p + n + ".beta"] = (ln.weight, False), (ln.bias, False)
    return out


CONFIG_KEYS = dict(pose="pose_dim", audio="audio_dim", styles="n_styles", n_seed="n_seed", c="latent_dim",
                   sd="style_dim", ad="audio_latent_dim", h="n_heads", e="head_dim", layers="n_layers",
                   ff="ff_dim", p="dropout", window="local_window", mem_len="mem_len")


def save_unigesture(model, ckpt_dir, chunk_len, cond_mask_prob=0.1, diffusion_steps=1000):
    """Writes `model` as `BodyDenoiser::save` does: `ckpt_dir/config.json` + `ckpt_dir/model.safetensors`."""
    from safetensors.torch import save_file

    os.makedirs(ckpt_dir, exist_ok=True)

    t = {}
    for name, lin in _linears(model):
        t[name + ".weight"] = lin.weight.detach().t()
        t[name + ".bias"] = lin.bias.detach()
    for name, (p, tr) in _layer_tensors(model).items():
        t[name] = p.detach().t() if tr else p.detach()
    if model.kind == "rotary":
        c = model.c
        for i, l in enumerate(model.enc.layers):
            p = f"layers.{i}."
            w, b = l.self_attn.in_proj_weight.detach(), l.self_attn.in_proj_bias.detach()
            t[p + "q.weight"], t[p + "q.bias"] = w[:c].t(), b[:c]
            t[p + "kv.weight"], t[p + "kv.bias"] = w[c:].t(), b[c:]
            t[p + "o.weight"], t[p + "o.bias"] = l.self_attn.out_proj.weight.detach().t(), l.self_attn.out_proj.bias.detach()
            for n, lin in [("ff1", l.linear1), ("ff2", l.linear2)]:
                t[p + n + ".weight"], t[p + n + ".bias"] = lin.weight.detach().t(), lin.bias.detach()
            for n, ln in [("norm1", l.norm1), ("norm2", l.norm2)]:
                t[p + n + ".gamma"], t[p + n + ".beta"] = ln.weight.detach(), ln.bias.detach()
    save_file({k: v.contiguous().float() for k, v in sorted(t.items())}, os.path.join(ckpt_dir, "model.safetensors"))
    cfg = {v: model.kw[k] for k, v in CONFIG_KEYS.items()}
    cfg.update(chunk_len=chunk_len, global_attention="TransformerXl" if model.kind == "xl" else "Rotary",
               cond_mask_prob=cond_mask_prob, diffusion_steps=diffusion_steps)
    with open(os.path.join(ckpt_dir, "config.json"), "w") as f:
        json.dump(cfg, f, indent=2)


def load_unigesture(ckpt_dir):
    """The twin of the `BodyDenoiser` checkpoint folder `ckpt_dir`, in eval mode."""
    from safetensors.torch import load_file

    with open(os.path.join(ckpt_dir, "config.json")) as f:
        cfg = json.load(f)
    path = os.path.join(ckpt_dir, "model.safetensors")
    kind = {"TransformerXl": "xl", "Rotary": "rotary"}[cfg["global_attention"]]
    model = Denoiser(kind, **{k: cfg[v] for k, v in CONFIG_KEYS.items()}).eval()
    t = load_file(path)
    used = set()

    def put(param, name, transpose=False):
        v = t[name].t() if transpose else t[name]
        if tuple(v.shape) != tuple(param.shape):
            raise ValueError(f"{path}: {name} has shape {tuple(t[name].shape)}, the twin needs {tuple(param.shape)}")
        param.copy_(v)
        used.add(name)

    with torch.no_grad():
        for name, lin in _linears(model):
            put(lin.weight, name + ".weight", True)
            put(lin.bias, name + ".bias")
        for name, (p, tr) in _layer_tensors(model).items():
            put(p, name, tr)
        if kind == "rotary":
            c = model.c
            for i, l in enumerate(model.enc.layers):
                p = f"layers.{i}."
                w = torch.cat([t[p + "q.weight"].t(), t[p + "kv.weight"].t()], 0)
                b = torch.cat([t[p + "q.bias"], t[p + "kv.bias"]], 0)
                l.self_attn.in_proj_weight.copy_(w)
                l.self_attn.in_proj_bias.copy_(b)
                used.update(p + n for n in ["q.weight", "q.bias", "kv.weight", "kv.bias"])
                put(l.self_attn.out_proj.weight, p + "o.weight", True)
                put(l.self_attn.out_proj.bias, p + "o.bias")
                for n, lin in [("ff1", l.linear1), ("ff2", l.linear2)]:
                    put(lin.weight, p + n + ".weight", True)
                    put(lin.bias, p + n + ".bias")
                for n, ln in [("norm1", l.norm1), ("norm2", l.norm2)]:
                    put(ln.weight, p + n + ".gamma")
                    put(ln.bias, p + n + ".beta")
    unused = sorted(set(t) - used)
    if unused:
        raise ValueError(f"{path}: tensors the twin does not read: {unused}")
    return model


def parity_fixture(out_dir):
    """The fixture of crates/models/tests/torch_twin.rs (module docs)."""
    from safetensors.torch import save_file

    os.makedirs(out_dir, exist_ok=True)
    torch.manual_seed(1)
    pose, aud, sty, n_seed, frames, batch = 12, 6, 3, 4, 12, 2
    kw = dict(pose=pose, audio=aud, styles=sty, n_seed=n_seed, c=16, sd=4, ad=4, h=2, e=8, layers=2, ff=32,
              p=0.0, window=5, mem_len=8)  # dropout 0: the Rust test runs the training-device path too
    for kind in ["xl", "rotary"]:
        model = Denoiser(kind, **kw).eval()
        with torch.no_grad():
            for p in model.parameters():
                p.add_(0.3 * torch.randn(p.shape))
        name = {"xl": "transformer_xl", "rotary": "rotary"}[kind]
        ckpt = os.path.join(out_dir, name)
        save_unigesture(model, ckpt, chunk_len=frames)
        back = load_unigesture(ckpt)
        for (n, a), (_, b) in zip(model.state_dict().items(), back.state_dict().items()):
            assert torch.equal(a, b), n
        io = {
            "x_t": torch.randn(batch, frames, pose),
            "t": torch.tensor([0, 537], dtype=torch.int64),
            "seed": torch.randn(batch, n_seed, pose),
            "style": torch.eye(sty)[[2, 0]],
            "audio": torch.randn(batch, frames, aud),
            # sample 0 drops its seed, sample 1 its style
            "keep_seed": torch.tensor([[0.0], [1.0]]),
            "keep_style": torch.tensor([[1.0], [0.0]]),
        }
        args = (io["x_t"], io["t"], io["seed"], io["style"], io["audio"], io["keep_seed"], io["keep_style"])
        with torch.no_grad():
            io["x0"] = back(*args)
            if kind == "xl":
                io["prev_x0"] = torch.randn(batch, frames, pose)
                io["prev_seed"] = torch.randn(batch, n_seed, pose)
                io["prev_audio"] = torch.randn(batch, frames, aud)
                mem = back.trunk(io["prev_x0"], torch.zeros(batch, dtype=torch.int64), io["prev_seed"], io["style"],
                                 io["prev_audio"], io["keep_seed"], io["keep_style"], memory_only=True)[1]
                for i, m in enumerate(mem):
                    io[f"memory.{i}"] = m
                io["x0_with_memory"] = back(*args, memory=mem)
        save_file({k: v.contiguous() for k, v in io.items()}, os.path.join(out_dir, name + "_io.safetensors"))
        print(name, {k: tuple(v.shape) for k, v in io.items()})


def cosine_abar(steps=1000):
    f = lambda u: math.cos((u + 0.008) / 1.008 * math.pi / 2) ** 2
    betas = [min(1 - f((i + 1) / steps) / f(i / steps), 0.999) for i in range(steps)]
    return torch.cumprod(1 - torch.tensor(betas, dtype=torch.float64), 0).float()


def timeit(fn, warm, iters):
    for _ in range(warm):
        fn()
    ts = []
    for _ in range(iters):
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1e3)
    ts.sort()
    return ts[len(ts) // 2], ts[0]


def train_step_fn(model, n, ns, b, pose=453, aud=1024, sty=30):
    """One training step (memory pass, q_sample, forward, smooth L1, backward, AdamW)."""
    opt = torch.optim.AdamW(model.parameters(), lr=3e-5)
    abar = cosine_abar()
    motion, prev = torch.randn(b, n, pose), torch.randn(b, n, pose)
    seed, pseed = motion[:, :ns], prev[:, :ns]
    style = torch.eye(sty)[torch.arange(b) % sty]
    audio, paudio = torch.randn(b, n, aud), torch.randn(b, n, aud)

    def step():
        t = torch.randint(0, 1000, (b,))
        keep_seed = (torch.rand(b, 1) >= 0.1).float()
        keep_style = (torch.rand(b, 1) >= 0.1).float()
        with torch.no_grad():
            mem = model.trunk(prev, torch.zeros(b, dtype=torch.long), pseed, style, paudio, keep_seed, keep_style,
                              memory_only=True)[1]
        a = abar[t][:, None, None]
        xt = a.sqrt() * motion + (1 - a).sqrt() * torch.randn_like(motion)
        out = model(xt, t, seed, style, audio, keep_seed, keep_style, memory=mem)
        loss = F.smooth_l1_loss(out, motion)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    return step


def main():
    if len(sys.argv) == 3 and sys.argv[1] == "parity-fixture":
        parity_fixture(sys.argv[2])
        return
    torch.manual_seed(0)
    iters = int(sys.argv[1]) if len(sys.argv) > 1 else 10
    titers = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    if len(sys.argv) > 3:
        torch.set_num_threads(int(sys.argv[3]))
    print(f"torch {torch.__version__} threads={torch.get_num_threads()}")
    pose, aud, sty = 453, 1024, 30
    # (config name, network kwargs, frames, seed frames)
    configs = [("", {}, 144, 24),
               ("tiny ", dict(n_seed=4, c=32, sd=8, ad=8, h=4, e=8, layers=2, ff=64, mem_len=24), 24, 4)]
    for cname, kw, n, ns in configs:
        for kind in ["xl", "rotary"] if not cname else ["xl"]:
            model = Denoiser(kind, **kw).eval()
            for b in [1, 2]:
                x = torch.randn(b, n, pose)
                args = (x, torch.full((b,), 500), torch.randn(b, ns, pose), torch.eye(sty)[:b],
                        torch.randn(b, n, aud), torch.ones(b, 1), torch.ones(b, 1))
                with torch.no_grad():
                    mem = model.trunk(*args, memory_only=True)[1] if kind == "xl" else None
                    med, mn = timeit(lambda: model(*args, memory=mem), 3, iters)
                print(f"RESULT torch {cname}forward {kind} bs={b} median_ms={med:.2f} min_ms={mn:.2f}")
    for cname, kw, n, ns in configs:
        model = Denoiser("xl", **kw).train()
        med, mn = timeit(train_step_fn(model, n, ns, 32), 1, titers if not cname else 3 * titers)
        print(f"RESULT torch {cname}train_step xl bs=32 median_ms={med:.1f} min_ms={mn:.1f}")


if __name__ == "__main__":
    main()

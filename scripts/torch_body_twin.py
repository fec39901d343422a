#!/usr/bin/env python3
"""PyTorch twin of unigesture's body denoiser (crates/models/src/body.rs, attention.rs) for the
speed comparison printed by `cargo bench -p unigesture-train --bench body_denoiser`.

Same layers, widths and data flow as the Rust network (paper preset): timestep MLP, style /
seed / pose / audio linears, fuse 576 -> 256, cross-local attention (q = k = v = rotary(x),
causal window 6 with one window of look-back, dense masked product), Z token, 8 global layers
(Transformer-XL relative attention with u/v biases and memory, or the reference's rotary input +
nn.TransformerEncoder), output linear. Training step: the memory pass on the previous window
(no_grad, t = 0), q_sample, forward, smooth-L1 loss, backward, AdamW.

Prints lines `RESULT <name> median_ms=<x> min_ms=<y>`; run with /work/venv-torch/bin/python.
"""
import math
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
                return None, [h[:, 1:][:, -s.mem_len:].detach() for h in inputs]
        else:
            cos, sin = rotary_tables(n + 1, s.e)
            seq = s.enc(merge(rotary(heads(seq, s.h), cos, sin)))
        return s.out(seq[:, 1:]), inputs

    def forward(s, *a, **k):
        return s.trunk(*a, **k)[0]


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

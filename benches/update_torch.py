"""PyTorch reference for `successrl bench update`: the same SAC-style update as
successrl-deep's `Agent::update` (Appendix A.2 of the paper), on synthetic data, in the
strongest configuration PyTorch offers for it.

Networks: residual MLPs with LayerNorm (Dense -> LN -> ReLU, then blocks
x + LN(Dense(ReLU(LN(Dense(x)))))), a tanh-squashed Gaussian actor with log-std squashed
into [-5, 2], an ensemble of critics with mean aggregation of the next-state quantity.
One update = critic step (rule loss on n-step targets from Polyak-averaged target critics
at a fresh policy sample, entropy not bootstrapped, global-norm gradient clipping),
actor step (maximise the rule's readout minus alpha log pi through a frozen critic),
dual temperature step, Polyak update.

What makes it fast (each a flag, so every variant can be measured):
- `--ensemble batched` (default): the critic ensemble as one network with `[E, in, out]`
  weights, one `baddbmm` per layer (`loop`: E networks in a Python loop);
- fused Adam for every optimiser on CUDA, capturable when graphed; one
  `_foreach_lerp_` Polyak step; foreach gradient clipping;
- `--compile` (torch.compile of the losses with their backward passes, `--compile-mode`
  default, max-autotune-no-cudagraphs, reduce-overhead, ...);
- `--cuda-graph`: the whole update (both losses, backward passes, clipping, optimiser
  steps, Polyak) recorded as one CUDA graph and replayed, with or without `--compile`;
- `--bf16`: autocast of the losses (matrix products in bf16, the rest f32).
Data: `--data device` samples batch indices and the actor's noise on the device (inside
the graph); `--data host` draws them on the host with numpy and uploads them into static
device buffers before each update (as successrl's replay does).

Timing: `--warmup` untimed updates (the first one timed alone: the cold start, compile
and graph recording included), then `--repeats` runs of `--updates` timed updates;
prints one JSON line with the median updates/s and every repeat.
`--check` compares the batched ensemble with the loop (same weights, same batches) over
three updates instead: the losses and every parameter after them must agree.
"""

import argparse
import copy
import json
import math
import statistics
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F


class Block(nn.Module):
    def __init__(self, w):
        super().__init__()
        self.first, self.n1 = nn.Linear(w, w), nn.LayerNorm(w)
        self.second, self.n2 = nn.Linear(w, w), nn.LayerNorm(w)

    def forward(self, x):
        return x + self.n2(self.second(F.relu(self.n1(self.first(x)))))


class ResidualMlp(nn.Module):
    def __init__(self, inputs, outputs, width, depth):
        super().__init__()
        self.input, self.norm = nn.Linear(inputs, width), nn.LayerNorm(width)
        self.blocks = nn.ModuleList(Block(width) for _ in range((depth - 1) // 2))
        self.output = nn.Linear(width, outputs)
        nn.init.uniform_(self.output.weight, -1e-3, 1e-3)
        nn.init.uniform_(self.output.bias, -1e-3, 1e-3)

    def forward(self, x):
        h = F.relu(self.norm(self.input(x)))
        for b in self.blocks:
            h = b(h)
        return self.output(h)


class StackedLinear(nn.Module):
    """E independent `nn.Linear(i, o)` as `[E, i, o]` weights: one `baddbmm` for all."""

    def __init__(self, layers):
        super().__init__()
        self.weight = nn.Parameter(torch.stack([l.weight.detach().t() for l in layers]).contiguous())
        # `[E, o]`, viewed `[E, 1, o]`: a size-1 parameter dimension made torch.compile
        # return gradients of the wrong shape (torch 2.11, one member).
        self.bias = nn.Parameter(torch.stack([l.bias.detach() for l in layers]).contiguous())

    def forward(self, x):  # [E, B, i] -> [E, B, o]
        return torch.baddbmm(self.bias[:, None], x, self.weight)


class StackedLayerNorm(nn.Module):
    def __init__(self, norms):
        super().__init__()
        self.width = norms[0].normalized_shape
        self.weight = nn.Parameter(torch.stack([n.weight.detach() for n in norms]).contiguous())
        self.bias = nn.Parameter(torch.stack([n.bias.detach() for n in norms]).contiguous())

    def forward(self, x):
        return torch.addcmul(self.bias[:, None], F.layer_norm(x, self.width), self.weight[:, None])


class StackedMlp(nn.Module):
    """An ensemble of `ResidualMlp`s as one batched network (outputs `[E, B, K]`)."""

    def __init__(self, members):
        super().__init__()
        self.members = len(members)
        self.input = StackedLinear([m.input for m in members])
        self.norm = StackedLayerNorm([m.norm for m in members])
        self.blocks = nn.ModuleList(
            nn.ModuleList([
                StackedLinear([m.blocks[i].first for m in members]),
                StackedLayerNorm([m.blocks[i].n1 for m in members]),
                StackedLinear([m.blocks[i].second for m in members]),
                StackedLayerNorm([m.blocks[i].n2 for m in members]),
            ])
            for i in range(len(members[0].blocks))
        )
        self.output = StackedLinear([m.output for m in members])

    def forward(self, x):  # x [B, in], shared by the members
        h = F.relu(self.norm(self.input(x.expand(self.members, -1, -1))))
        for first, n1, second, n2 in self.blocks:
            h = h + n2(second(F.relu(n1(first(h)))))
        return self.output(h)


class LoopEnsemble(nn.Module):
    def __init__(self, members):
        super().__init__()
        self.nets = nn.ModuleList(members)

    def forward(self, x):
        return torch.stack([n(x) for n in self.nets])


def sample(actor, obs, noise):
    out = actor(obs)
    a = out.shape[1] // 2
    mean, raw = out[:, :a], torch.tanh(out[:, a:])
    log_std = -5.0 + 0.5 * 7.0 * (raw + 1.0)
    u = mean + log_std.exp() * noise
    gauss = -0.5 * noise**2 - log_std - 0.5 * math.log(2 * math.pi)
    jac = 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))
    return torch.tanh(u), (gauss - jac).sum(1)


class Rule:
    """Heads of td, psplus, psplus-log, hl-gauss and c51 (as successrl-deep's heads.rs),
    on outputs `[..., K]`; n-step targets as its targets.rs."""

    def __init__(self, name, bins, lo, hi, gamma, vlo, vhi):
        self.name, self.gamma, self.lo, self.hi = name, gamma, lo, hi
        self.outputs = bins if name in ("hl-gauss", "c51") else 1
        if name == "hl-gauss":
            self.edges = torch.linspace(vlo, vhi, bins + 1)
            self.centres = (self.edges[:-1] + self.edges[1:]) / 2
            self.sigma = 0.75 * (vhi - vlo) / bins
        if name == "c51":
            self.atoms = torch.linspace(vlo, vhi, bins)
            self.vlo, self.dz = vlo, (vhi - vlo) / (bins - 1)

    def value(self, out):
        if self.name == "td":
            return out[..., 0]
        if self.name in ("psplus", "psplus-log"):
            p = torch.sigmoid(out[..., 0])
            return ((self.hi - self.lo) * p + self.lo) / (1 - self.gamma)
        c = self.centres if self.name == "hl-gauss" else self.atoms
        return F.softmax(out, -1) @ c

    def readout(self, out):
        if self.name == "psplus":
            return torch.sigmoid(out[..., 0])
        if self.name == "psplus-log":
            return F.logsigmoid(out[..., 0])
        return self.value(out)

    def next(self, out):
        if self.name in ("psplus", "psplus-log"):
            return torch.sigmoid(out[..., 0])
        if self.name == "c51":
            return F.softmax(out, -1)
        return self.value(out)

    def target(self, rewards, mask, done, nxt):
        """`rewards`, `mask` `[B, n]`: `Σ_{k<j} γ^k r_k + γ^j (1 − d) ·` the next quantity."""
        n = rewards.shape[1]
        powers = self.gamma ** torch.arange(n, dtype=rewards.dtype, device=rewards.device)
        discount = self.gamma ** mask.sum(1)
        if self.name in ("psplus", "psplus-log"):
            p = (rewards - self.lo) / (self.hi - self.lo)
            tail = torch.where(done > 0.5, -self.lo / (self.hi - self.lo), nxt)
            return (1 - self.gamma) * (p * mask * powers).sum(1) + discount * tail
        total = (rewards * mask * powers).sum(1)
        g = discount * (1 - done)
        if self.name == "c51":
            tz = ((total[:, None] + g[:, None] * self.atoms[None]) - self.vlo) / self.dz
            tz = tz.clamp(0, len(self.atoms) - 1)
            idx = torch.arange(len(self.atoms), dtype=tz.dtype, device=tz.device)
            w = (1 - (tz[:, :, None] - idx[None, None]).abs()).clamp(0, 1)
            return torch.bmm(nxt[:, None], w)[:, 0]
        y = total + g * nxt
        if self.name == "hl-gauss":
            y = y.clamp(self.edges[0], self.edges[-1])
            cdf = torch.erf((self.edges[None] - y[:, None]) / (self.sigma * math.sqrt(2)))
            mass = cdf[:, 1:] - cdf[:, :-1]
            return mass / (cdf[:, -1:] - cdf[:, :1])
        return y

    def loss(self, out, y):
        """Per-row loss of `[E, B, K]` outputs against one target `[B]` / `[B, K]`."""
        if self.name == "td":
            return 0.5 * (out[..., 0] - y) ** 2
        if self.name in ("psplus", "psplus-log"):
            return F.binary_cross_entropy_with_logits(out[..., 0], y.expand_as(out[..., 0]), reduction="none")
        return -(F.log_softmax(out, -1) * y).sum(-1)


def parse():
    p = argparse.ArgumentParser()
    p.add_argument("--rule", default="psplus")
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--width", type=int, default=256)
    p.add_argument("--depth", type=int, default=3)
    p.add_argument("--actor-width", type=int, default=256)
    p.add_argument("--actor-depth", type=int, default=3)
    p.add_argument("--critics", type=int, default=2)
    p.add_argument("--bins", type=int, default=51)
    p.add_argument("--n-step", type=int, default=1)
    p.add_argument("--grad-clip", type=float, default=None, help="global gradient-norm clip of the critic and actor steps")
    p.add_argument("--obs-dim", type=int, default=17)
    p.add_argument("--action-dim", type=int, default=6)
    p.add_argument("--warmup", type=int, default=5)
    p.add_argument("--updates", type=int, default=50)
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--device", default="cpu", help="cpu or cuda (fp32 matmuls; --tf32 allows TF32)")
    p.add_argument("--tf32", action="store_true")
    p.add_argument("--bf16", action="store_true", help="bf16 autocast of the losses (matrix products in bf16)")
    p.add_argument("--ensemble", default="batched", choices=["batched", "loop"])
    p.add_argument("--data", default="device", choices=["device", "host"])
    p.add_argument("--compile", action="store_true", help="torch.compile the losses")
    p.add_argument("--compile-mode", default="default", help="torch.compile mode (default, max-autotune-no-cudagraphs, reduce-overhead, ...)")
    p.add_argument("--cuda-graph", action="store_true", help="record the whole update as one CUDA graph and replay it")
    p.add_argument("--check", action="store_true", help="compare the batched ensemble with the loop on one update")
    p.add_argument("--profile", type=int, default=0,
                   help="after the timing, record this many updates with torch.profiler (CUDA kernels, graph replays included)")
    p.add_argument("--profile-out", default=None,
                   help="with --profile: write each kernel's name, launches and GPU time per update here (JSON)")
    a = p.parse_args()
    if a.profile and not a.device.startswith("cuda"):
        p.error("--profile needs --device cuda")
    if a.cuda_graph and not a.device.startswith("cuda"):
        p.error("--cuda-graph needs --device cuda")
    if min(a.batch, a.width, a.depth, a.critics, a.n_step, a.updates, a.repeats) < 1 or a.warmup < 1:
        p.error("--batch, --width, --depth, --critics, --n-step, --updates, --repeats and --warmup must be at least 1")
    return a


class Update:
    """Networks, optimisers and one update step, built for the flags `a`."""

    def __init__(self, a, ensemble, seed=0):
        torch.manual_seed(seed)
        gamma, lo, hi = 0.99, -1.0, 1.0
        self.a = a
        self.rule = rule = Rule(a.rule, a.bins, lo, hi, gamma, lo / (1 - gamma), hi / (1 - gamma))
        o, act = a.obs_dim, a.action_dim
        self.actor = ResidualMlp(o, 2 * act, a.actor_width, a.actor_depth)
        members = [ResidualMlp(o + act, rule.outputs, a.width, a.depth) for _ in range(a.critics)]
        wrap = StackedMlp if ensemble == "batched" else LoopEnsemble
        self.critics = wrap(members)
        self.target = wrap(copy.deepcopy(members))
        self.target.load_state_dict(self.critics.state_dict())
        for prm in self.target.parameters():
            prm.requires_grad_(False)
        self.log_alpha = torch.zeros(1, requires_grad=True)
        cuda = a.device.startswith("cuda")
        # Fused Adam kernels on CUDA; a recorded graph needs the step counts on the device.
        opts = dict(lr=3e-4, fused=cuda, capturable=a.cuda_graph)
        self.opt_c = torch.optim.Adam(self.critics.parameters(), **opts)
        self.opt_a = torch.optim.Adam(self.actor.parameters(), **opts)
        self.opt_t = torch.optim.Adam([self.log_alpha], **opts)
        self.target_params, self.critic_params = list(self.target.parameters()), list(self.critics.parameters())
        self.target_entropy = -0.5 * act
        self.critic_loss, self.actor_loss = self._critic_loss, self._actor_loss
        if a.compile:
            # The losses (networks, heads, sampling) compiled with their backward passes
            # (AOTAutograd); the optimiser steps are fused kernels.
            self.critic_loss = torch.compile(self._critic_loss, mode=a.compile_mode)
            self.actor_loss = torch.compile(self._actor_loss, mode=a.compile_mode)

    def autocast(self):
        # No weight-cast cache under graph capture (PyTorch's advice for autocast in graphs).
        return torch.autocast(self.a.device.split(":")[0], dtype=torch.bfloat16, enabled=self.a.bf16,
                              cache_enabled=not self.a.cuda_graph)

    def _critic_loss(self, obs, action, rewards, mask, done, nobs, next_noise):
        with self.autocast():
            with torch.no_grad():
                na, _ = sample(self.actor, nobs, next_noise)
                nxt = self.rule.next(self.target(torch.cat([nobs, na], 1)).float()).mean(0)
                y = self.rule.target(rewards, mask, done, nxt)
            out = self.critics(torch.cat([obs, action], 1)).float()
            # Each member's batch mean, summed over members (successrl's critic loss).
            return self.rule.loss(out, y).mean(-1).sum()

    def _actor_loss(self, obs, noise, alpha):
        with self.autocast():
            a_, logp = sample(self.actor, obs, noise)
            readout = self.rule.readout(self.critics(torch.cat([obs, a_], 1)).float()).mean(0)
            return (alpha * logp.float() - readout).mean(), logp.float()

    def clip(self, params):
        if self.a.grad_clip is not None:
            torch.nn.utils.clip_grad_norm_(params, self.a.grad_clip, foreach=True)

    def step(self, batch):
        if self.a.compile and self.a.compile_mode == "reduce-overhead":
            # A new iteration for torch.compile's own CUDA graphs: the last one's outputs
            # (read after the next loss ran) are not to be overwritten before.
            torch.compiler.cudagraph_mark_step_begin()
        obs, action, rewards, mask, done, nobs, next_noise, noise = batch
        loss = self.critic_loss(obs, action, rewards, mask, done, nobs, next_noise)
        # Copies of the scalars returned (reduce-overhead reuses its graphs' output memory).
        loss_value = loss.detach().clone()
        self.opt_c.zero_grad(set_to_none=True)
        loss.backward()
        self.clip(self.critic_params)
        self.opt_c.step()
        for prm in self.critic_params:
            prm.requires_grad_(False)
        alpha = self.log_alpha.exp().detach()
        actor_loss, logp = self.actor_loss(obs, noise, alpha)
        actor_value, logp = actor_loss.detach().clone(), logp.detach().clone()
        self.opt_a.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.clip(list(self.actor.parameters()))
        self.opt_a.step()
        for prm in self.critic_params:
            prm.requires_grad_(True)
        t_loss = (self.log_alpha.exp() * (-logp - self.target_entropy)).mean()
        self.opt_t.zero_grad(set_to_none=True)
        t_loss.backward()
        self.opt_t.step()
        with torch.no_grad():
            torch._foreach_lerp_(self.target_params, self.critic_params, 0.005)
        return loss_value, actor_value


class Data:
    """Synthetic transitions (4096 of them) and how each update's batch is drawn."""

    ROWS = 4096

    def __init__(self, a):
        g = np.random.default_rng(0)
        o, act, n = a.obs_dim, a.action_dim, a.n_step
        self.host = [
            g.standard_normal((self.ROWS, o), dtype=np.float32),
            g.uniform(-1, 1, (self.ROWS, act)).astype(np.float32),
            g.uniform(-1, 1, (self.ROWS, n)).astype(np.float32),
            np.ones((self.ROWS, n), dtype=np.float32),
            np.zeros(self.ROWS, dtype=np.float32),
            g.standard_normal((self.ROWS, o), dtype=np.float32),
        ]
        self.device = [torch.from_numpy(x).to(a.device) for x in self.host]
        self.a, self.rng = a, g
        if a.data == "host":
            # Static device buffers the recorded graph reads; the host fills pinned ones.
            self.static = [torch.empty((a.batch,) + x.shape[1:], device=a.device) for x in self.host]
            self.static += [torch.empty(a.batch, act, device=a.device) for _ in range(2)]
            pin = a.device.startswith("cuda")
            self.pinned = [torch.empty(x.shape, pin_memory=pin, device="cpu") for x in self.static]

    def batch(self):
        """Device mode: drawn on the device (graph-safe generator: each replay draws anew)."""
        a = self.a
        if a.data == "host":
            return self.static
        i = torch.randint(0, self.ROWS, (a.batch,), device=a.device)
        noise = [torch.randn(a.batch, a.action_dim, device=a.device) for _ in range(2)]
        return [d[i] for d in self.device] + noise

    def upload(self):
        """Host mode: indices and noise drawn with numpy, copied into the static buffers."""
        if self.a.data != "host":
            return
        i = self.rng.integers(0, self.ROWS, self.a.batch)
        fresh = [x[i] for x in self.host] + [
            self.rng.standard_normal((self.a.batch, self.a.action_dim), dtype=np.float32) for _ in range(2)
        ]
        for pinned, static, x in zip(self.pinned, self.static, fresh):
            pinned.numpy()[...] = x
            static.copy_(pinned, non_blocking=True)


def check(a):
    """The batched ensemble against the loop: same initial weights, same batch."""
    a.data, a.compile, a.cuda_graph = "device", False, False
    data = Data(a)
    torch.manual_seed(1)
    batches = [data.batch() for _ in range(3)]
    loop, batched = Update(a, "loop"), Update(a, "batched")
    # Three updates: the later losses also see the first steps' parameters.
    losses = [[x for b in batches for x in u.step(b)] for u in (loop, batched)]
    worst = max(abs(x.item() - y.item()) / max(1.0, abs(y.item())) for x, y in zip(*losses))
    # Each batched parameter against the loop members' parameters, stacked in its layout.
    diffs = []
    for name, prm in batched.critics.named_parameters():
        parts = name.split(".")
        members = []
        for m in loop.critics.nets:
            if parts[0] == "blocks":
                block = m.blocks[int(parts[1])]
                sub = (block.first, block.n1, block.second, block.n2)[int(parts[2])]
            else:
                sub = getattr(m, parts[0])
            w = getattr(sub, parts[-1]).detach()
            if isinstance(sub, nn.Linear) and parts[-1] == "weight":
                w = w.t()
            members.append(w.reshape(prm.shape[1:]))
        diffs.append((torch.stack(members) - prm.detach()).abs().max().item())
    actor = max(
        (p - q).abs().max().item() for p, q in zip(loop.actor.parameters(), batched.actor.parameters())
    )
    print(json.dumps({"check": a.rule, "loss_rel": worst, "critic_max": max(diffs), "actor_max": actor}))
    return worst < 1e-4 and max(diffs) < 1e-5 and actor < 1e-5


def profile(a, step):
    """Kernels of `a.profile` updates by name (launches and GPU microseconds per update),
    from the profiler's CUPTI records: a replayed graph's kernels are recorded one by one,
    with their real durations (they run back to back, as in the timed updates)."""
    from torch.autograd import DeviceType
    from torch.profiler import ProfilerActivity
    from torch.profiler import profile as record

    torch.cuda.synchronize()
    with record(activities=[ProfilerActivity.CUDA]) as prof:
        for _ in range(a.profile):
            step()
        torch.cuda.synchronize()
    kernels = {}
    for e in prof.events():
        if e.device_type != DeviceType.CUDA or e.name.startswith("Memcpy") or e.name.startswith("Memset"):
            continue
        k = kernels.setdefault(e.name, [0, 0.0])
        k[0] += 1
        k[1] += e.device_time if hasattr(e, "device_time") else e.cuda_time
    rows = [{"name": n, "launches": c / a.profile, "us": t / a.profile} for n, (c, t) in kernels.items()]
    rows.sort(key=lambda r: -r["us"])
    if a.profile_out:
        with open(a.profile_out, "w") as f:
            json.dump({"updates": a.profile, "kernels": rows}, f)


def main():
    a = parse()
    torch.set_num_threads(a.threads)
    # Every tensor and module below is created on the device.
    torch.set_default_device(a.device)
    torch.backends.cuda.matmul.allow_tf32 = a.tf32
    torch.backends.cudnn.allow_tf32 = a.tf32
    if a.check:
        raise SystemExit(0 if check(a) else 1)
    u = Update(a, a.ensemble)
    data = Data(a)

    def step():
        data.upload()
        loss, actor_loss = u.step(data.batch())
        return loss.item() + actor_loss.item()

    cold = time.perf_counter()
    if a.cuda_graph:
        # torch's recipe: warm up on a side stream, record one update, replay it.
        side = torch.cuda.Stream()
        side.wait_stream(torch.cuda.current_stream())
        with torch.cuda.stream(side):
            for _ in range(3):
                data.upload()
                u.step(data.batch())
        torch.cuda.current_stream().wait_stream(side)
        graph = torch.cuda.CUDAGraph()
        with torch.cuda.graph(graph):
            recorded = u.step(data.batch())

        def step():
            data.upload()
            graph.replay()
            return recorded[0].item() + recorded[1].item()

    step()
    cold_s = time.perf_counter() - cold
    start = time.perf_counter()
    for _ in range(a.warmup - 1):
        step()
    warmup_s = cold_s + time.perf_counter() - start
    rates = []
    for _ in range(a.repeats):
        start = time.perf_counter()
        for _ in range(a.updates):
            last = step()
        # step() ends in .item(), a device synchronisation, so the timing is complete.
        rates.append(a.updates / (time.perf_counter() - start))
    if a.profile:
        profile(a, step)
    if not math.isfinite(last):
        raise SystemExit(f"update_torch.py: the losses are not finite ({last})")
    extra = {}
    if a.device.startswith("cuda"):
        extra = {"gpu": torch.cuda.get_device_name(), "peak_memory_gib": torch.cuda.max_memory_allocated() / 2**30}
    print(json.dumps({
        "updates_per_s": statistics.median(rates), "repeats": rates, "torch": torch.__version__,
        "threads": a.threads, "device": a.device, "tf32": a.tf32, "bf16": a.bf16,
        "compile": a.compile and a.compile_mode, "cuda_graph": a.cuda_graph, "ensemble": a.ensemble,
        "data": a.data, "n_step": a.n_step, "grad_clip": a.grad_clip, "cold_start_s": cold_s,
        "warmup_s": warmup_s, **extra,
    }))


if __name__ == "__main__":
    main()

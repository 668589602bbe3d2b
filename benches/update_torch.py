"""PyTorch reference for `successrl bench update`: the same SAC-style update as
successrl-deep's `Agent::update` (Appendix A.2 of the paper), on synthetic data.

Networks: residual MLPs with LayerNorm (Dense -> LN -> ReLU, then blocks
x + LN(Dense(ReLU(LN(Dense(x)))))), a tanh-squashed Gaussian actor with log-std squashed
into [-5, 2], an ensemble of critics with mean aggregation of the next-state quantity.
One update = critic step (rule loss on targets from Polyak-averaged target critics at a
fresh policy sample, entropy not bootstrapped), actor step (maximise the rule's readout
minus alpha log pi through a frozen critic), dual temperature step, Polyak update.
Prints one JSON line: {"updates_per_s": ..., "torch": ..., "threads": ...}.
"""

import argparse
import json
import math
import time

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


def sample(actor, obs):
    out = actor(obs)
    a = out.shape[1] // 2
    mean, raw = out[:, :a], torch.tanh(out[:, a:])
    log_std = -5.0 + 0.5 * 7.0 * (raw + 1.0)
    noise = torch.randn_like(mean)
    u = mean + log_std.exp() * noise
    gauss = -0.5 * noise**2 - log_std - 0.5 * math.log(2 * math.pi)
    jac = 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))
    return torch.tanh(u), (gauss - jac).sum(1)


class Rule:
    """Heads of td, psplus, psplus-log, hl-gauss and c51 (as successrl-deep's heads.rs)."""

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
            return out[:, 0]
        if self.name in ("psplus", "psplus-log"):
            p = torch.sigmoid(out[:, 0])
            return ((self.hi - self.lo) * p + self.lo) / (1 - self.gamma)
        c = self.centres if self.name == "hl-gauss" else self.atoms
        return F.softmax(out, 1) @ c

    def readout(self, out):
        if self.name == "psplus":
            return torch.sigmoid(out[:, 0])
        if self.name == "psplus-log":
            return F.logsigmoid(out[:, 0])
        return self.value(out)

    def next(self, out):
        if self.name in ("psplus", "psplus-log"):
            return torch.sigmoid(out[:, 0])
        if self.name == "c51":
            return F.softmax(out, 1)
        return self.value(out)

    def target(self, r, done, nxt):
        g = self.gamma * (1 - done)
        if self.name in ("psplus", "psplus-log"):
            tail = torch.where(done > 0.5, -self.lo / (self.hi - self.lo), nxt)
            return (1 - self.gamma) * (r - self.lo) / (self.hi - self.lo) + self.gamma * tail
        if self.name == "c51":
            tz = ((r[:, None] + g[:, None] * self.atoms[None]) - self.vlo) / self.dz
            tz = tz.clamp(0, len(self.atoms) - 1)
            idx = torch.arange(len(self.atoms), dtype=tz.dtype, device=tz.device)
            w = (1 - (tz[:, :, None] - idx[None, None]).abs()).clamp(0, 1)
            return torch.bmm(nxt[:, None], w)[:, 0]
        y = r + g * nxt
        if self.name == "hl-gauss":
            y = y.clamp(self.edges[0], self.edges[-1])
            cdf = torch.erf((self.edges[None] - y[:, None]) / (self.sigma * math.sqrt(2)))
            mass = cdf[:, 1:] - cdf[:, :-1]
            return mass / (cdf[:, -1:] - cdf[:, :1])
        return y

    def loss(self, out, y):
        if self.name == "td":
            return 0.5 * (out[:, 0] - y) ** 2
        if self.name in ("psplus", "psplus-log"):
            return F.binary_cross_entropy_with_logits(out[:, 0], y, reduction="none")
        return -(F.log_softmax(out, 1) * y).sum(1)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--rule", default="psplus")
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--width", type=int, default=256)
    p.add_argument("--depth", type=int, default=3)
    p.add_argument("--actor-width", type=int, default=256)
    p.add_argument("--actor-depth", type=int, default=3)
    p.add_argument("--critics", type=int, default=2)
    p.add_argument("--bins", type=int, default=51)
    p.add_argument("--obs-dim", type=int, default=17)
    p.add_argument("--action-dim", type=int, default=6)
    p.add_argument("--warmup", type=int, default=5)
    p.add_argument("--updates", type=int, default=50)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--device", default="cpu", help="cpu or cuda (fp32 matmuls; --tf32 allows TF32)")
    p.add_argument("--tf32", action="store_true")
    p.add_argument("--bf16", action="store_true", help="bf16 autocast of the losses (matrix products in bf16)")
    p.add_argument("--compile", action="store_true", help="torch.compile the losses, fused Adam on CUDA")
    p.add_argument("--compile-mode", default="default", help="torch.compile mode (default, max-autotune, ...)")
    p.add_argument("--cuda-graph", action="store_true", help="record the whole update as one CUDA graph (torch.cuda.graph, capturable Adam) and replay it")
    a = p.parse_args()
    if a.cuda_graph and not a.device.startswith("cuda"):
        p.error("--cuda-graph needs --device cuda")
    torch.set_num_threads(a.threads)
    # Every tensor and module below is created on the device.
    torch.set_default_device(a.device)
    torch.backends.cuda.matmul.allow_tf32 = a.tf32
    torch.backends.cudnn.allow_tf32 = a.tf32
    torch.manual_seed(0)
    gamma, lo, hi = 0.99, -1.0, 1.0
    rule = Rule(a.rule, a.bins, lo, hi, gamma, lo / (1 - gamma), hi / (1 - gamma))
    o, act = a.obs_dim, a.action_dim
    actor = ResidualMlp(o, 2 * act, a.actor_width, a.actor_depth)
    critics = nn.ModuleList(
        ResidualMlp(o + act, rule.outputs, a.width, a.depth) for _ in range(a.critics)
    )
    target = nn.ModuleList(
        ResidualMlp(o + act, rule.outputs, a.width, a.depth) for _ in range(a.critics)
    )
    target.load_state_dict(critics.state_dict())
    log_alpha = torch.zeros(1, requires_grad=True)
    fused = a.compile and a.device.startswith("cuda")
    # A recorded graph needs the optimisers' step counts on the device (capturable).
    cap = a.cuda_graph
    opt_c = torch.optim.Adam(critics.parameters(), lr=3e-4, fused=fused, capturable=cap)
    opt_a = torch.optim.Adam(actor.parameters(), lr=3e-4, fused=fused, capturable=cap)
    opt_t = torch.optim.Adam([log_alpha], lr=3e-4, capturable=cap)
    target_params, critic_params = list(target.parameters()), list(critics.parameters())
    n = a.batch
    data = [torch.randn(4096, o), torch.rand(4096, act) * 2 - 1, torch.rand(4096) * 2 - 1, torch.randn(4096, o)]

    # bf16 autocast: matrix products in bf16, the rest f32 (successrl's matmul_precision).
    autocast = lambda: torch.autocast(a.device.split(":")[0], dtype=torch.bfloat16, enabled=a.bf16)  # noqa: E731

    def critic_loss(obs, action, r, done, nobs):
        with autocast():
            return critic_loss_f32(obs, action, r, done, nobs).float()

    def actor_loss(obs, alpha):
        with autocast():
            loss, logp = actor_loss_f32(obs, alpha)
            return loss.float(), logp.float()

    def critic_loss_f32(obs, action, r, done, nobs):
        with torch.no_grad():
            na, _ = sample(actor, nobs)
            x = torch.cat([nobs, na], 1)
            nxt = torch.stack([rule.next(t(x)) for t in target]).mean(0)
            y = rule.target(r, done, nxt)
        x = torch.cat([obs, action], 1)
        return sum(rule.loss(c(x), y).mean() for c in critics)

    def actor_loss_f32(obs, alpha):
        a_, logp = sample(actor, obs)
        x = torch.cat([obs, a_], 1)
        readout = torch.stack([rule.readout(c(x)) for c in critics]).mean(0)
        return (alpha * logp - readout).mean(), logp

    if a.compile:
        # The losses (networks, heads, sampling) are compiled with their backward passes
        # (AOTAutograd); optimiser steps use fused Adam kernels.
        critic_loss = torch.compile(critic_loss, mode=a.compile_mode)
        actor_loss = torch.compile(actor_loss, mode=a.compile_mode)

    def update_body():
        i = torch.randint(0, 4096, (n,))
        obs, action, r, nobs = (d[i] for d in data)
        done = torch.zeros(n)
        loss = critic_loss(obs, action, r, done, nobs)
        opt_c.zero_grad(set_to_none=True)
        loss.backward()
        opt_c.step()
        for prm in critics.parameters():
            prm.requires_grad_(False)
        alpha = log_alpha.exp().detach()
        actor_loss_value, logp = actor_loss(obs, alpha)
        opt_a.zero_grad(set_to_none=True)
        actor_loss_value.backward()
        opt_a.step()
        for prm in critics.parameters():
            prm.requires_grad_(True)
        entropy = -logp.detach()
        t_loss = (log_alpha.exp() * (entropy + 0.5 * act)).mean()
        opt_t.zero_grad(set_to_none=True)
        t_loss.backward()
        opt_t.step()
        with torch.no_grad():
            torch._foreach_lerp_(target_params, critic_params, 0.005)
        return loss, actor_loss_value

    def update():
        loss, actor_loss_value = update_body()
        return loss.item() + actor_loss_value.item()

    if a.cuda_graph:
        # torch's recipe: warm up on a side stream, record one update, replay it (the
        # batch indices come from the graph-safe CUDA generator, so each replay samples anew).
        side = torch.cuda.Stream()
        side.wait_stream(torch.cuda.current_stream())
        with torch.cuda.stream(side):
            for _ in range(3):
                update_body()
        torch.cuda.current_stream().wait_stream(side)
        graph = torch.cuda.CUDAGraph()
        with torch.cuda.graph(graph):
            recorded = update_body()

        def update():
            graph.replay()
            return recorded[0].item() + recorded[1].item()

    cold = time.perf_counter()
    for _ in range(a.warmup):
        update()
    warmup_s = time.perf_counter() - cold
    start = time.perf_counter()
    for _ in range(a.updates):
        update()
    elapsed = time.perf_counter() - start
    # update() ends in .item(), a device synchronisation, so the timing is complete.
    extra = {}
    if a.device.startswith("cuda"):
        extra = {"gpu": torch.cuda.get_device_name(), "peak_memory_gib": torch.cuda.max_memory_allocated() / 2**30}
    print(json.dumps({"updates_per_s": a.updates / elapsed, "torch": torch.__version__, "threads": a.threads, "device": a.device, "tf32": a.tf32, "compile": a.compile and a.compile_mode, "cuda_graph": a.cuda_graph, "bf16": a.bf16, "warmup_s": warmup_s, **extra}))


if __name__ == "__main__":
    main()

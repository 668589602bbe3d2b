"""PyTorch reference for `successrl bench matmul`: a dense layer's three matrix products
(forward X @ W, input gradient dY @ W.T, weight gradient X.T @ dY) at `rows x width`
operands (with --members, batched over that many independent layers), timed after warm-up with a device synchronisation around the timed loop.
Prints one JSON line: {"tflops": [forward, input grad, weight grad], "torch": ...}.
"""

import argparse
import json
import time

import torch


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--rows", type=int, required=True)
    p.add_argument("--width", type=int, required=True)
    p.add_argument("--members", type=int, default=1, help="independent layers, one batched product")
    p.add_argument("--precision", choices=["f32", "bf16"], default="f32")
    p.add_argument("--device", default="cpu")
    p.add_argument("--tf32", action="store_true", help="let f32 products use TF32")
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--reps", type=int, default=20)
    args = p.parse_args()
    torch.backends.cuda.matmul.allow_tf32 = args.tf32
    dtype = torch.bfloat16 if args.precision == "bf16" else torch.float32
    dev = torch.device(args.device)
    g = torch.Generator().manual_seed(0)

    def draw(r, c):
        k = 1.0 / r**0.5  # nn.Linear's scale, as the Rust side draws them
        return ((torch.rand(args.members, r, c, generator=g) * 2 - 1) * k).to(dev, dtype)

    x, w, dy = draw(args.rows, args.width), draw(args.width, args.width), draw(args.rows, args.width)
    products = [lambda: x @ w, lambda: dy @ w.mT, lambda: x.mT @ dy]
    flops = 2.0 * args.members * args.rows * args.width * args.width
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    tflops = []
    for f in products:
        for _ in range(args.warmup):
            f()
        sync()
        t0 = time.perf_counter()
        for _ in range(args.reps):
            f()
        sync()
        tflops.append(flops / ((time.perf_counter() - t0) / args.reps) / 1e12)
    print(json.dumps({"tflops": tflops, "torch": torch.__version__}))


if __name__ == "__main__":
    main()

"""Reads the output folder of benches/gpu_batch.sh (all.tar.xz unpacked) and prints one
line per measurement: updates/s, warm-up s, peak MiB, and the graph runs' eager speed and
distances; for `bench matmul`, (successrl, pytorch) TFLOP/s per product. Usage: python3 benches/gpu_table.py DIR"""
import glob, json, os, re, sys
d = sys.argv[1]
rows = {}
for f in sorted(glob.glob(d + "/*.txt")):
    name = os.path.basename(f)[:-4]
    if name in ("log", "gpu"): continue
    t = open(f, errors="replace").read()
    mem = open(f[:-4] + ".mem").read().strip() if os.path.exists(f[:-4] + ".mem") else "?"
    r = {"mem": mem}
    m = re.search(r"^successrl\s+([\d.]+) updates/s\s+\((\d+) warm-up updates took ([\d.]+) s", t, re.M)
    if m: r.update(ups=float(m[1]), warm=float(m[3]))
    m = re.search(r"^cold start\s+([\d.]+) s", t, re.M)
    if m: r["cold"] = float(m[1])
    m = re.search(r"^population\s+([\d.]+) seed-updates/s\s+\((\d+) seeds", t, re.M)
    if m: r["seed_ups"], r["seeds"] = float(m[1]), int(m[2])
    m = re.search(r"^eager\s+([\d.]+) updates/s", t, re.M)
    if m: r["eager"] = float(m[1])
    m = re.search(r"graph vs eager: max \|Δθ\| (\S+), .*? (\S+); eager vs eager \(control\): (\S+), (\S+);", t)
    if m: r["max"], r["rel"], r["control_max"], r["control_rel"] = m[1], m[2], m[3], m[4]
    m = re.search(r"^repeats\s+([\d., ]+) updates/s", t, re.M)
    if m: r["repeats"] = [float(x) for x in m[1].split(",")]
    m = re.search(r"^model\s+([\d.]+) GFLOP", t, re.M)
    if m: r["gflop"] = float(m[1])
    for line in t.splitlines():
        if line.startswith("{") and "updates_per_s" in line:
            j = json.loads(line); r.update(ups=j["updates_per_s"], warm=j["warmup_s"], torch_gib=j.get("peak_memory_gib"),
                                           cold=j.get("cold_start_s"), repeats=j.get("repeats"))
    mm = re.findall(r"successrl\s+([\d.]+) TFLOP/s(?:\s+pytorch\s+([\d.]+) TFLOP/s)?", t)
    if mm: r.update(ups=None, tflops=[(float(a), float(b) if b else None) for a, b in mm])
    if "warning" in t: r["warning"] = [l for l in t.splitlines() if "warning" in l][0][:200]
    if "ups" not in r: r["fail"] = t.strip().splitlines()[-1][:200] if t.strip() else "empty"
    rows[name] = r
for k, v in rows.items(): print(k, v)

# One row per preset and rule: updates/s per variant, and the best successrl variant
# against the best PyTorch variant of any kind (eager, graphed, compiled) in the folder.
OURS = ("burn-", "fa-", "tch-")
by = {}
for k, v in rows.items():
    m = re.match(r"(.+)-(d4rl|exorl|mt80)-(\w+)$", k)
    if m and v.get("ups"): by.setdefault((m[2], m[3]), {})[m[1]] = v
print()
for (preset, rule), vs in sorted(by.items()):
    cells = ", ".join(f"{n} {v['ups']:.2f}" + (f" (eager {v['eager']:.2f})" if "eager" in v else "")
                      + (f" (cold {v['cold']:.1f} s)" if v.get("cold") is not None else "")
                      + (f" ({v['seeds']} seeds: {v['seed_ups']:.2f} seed-updates/s)" if "seeds" in v else "")
                      for n, v in sorted(vs.items()))
    # A population's update trains several seeds: it is compared per seed in its own cell,
    # not as one update against torch.compile's.
    ours = max(((v["ups"], n) for n, v in vs.items() if n.startswith(OURS) and "seeds" not in v), default=None)
    comp = max(((v["ups"], n) for n, v in vs.items() if not n.startswith(OURS)), default=None)
    ratio = f"; best {ours[1]} / best {comp[1]} = {ours[0] / comp[0]:.2f}x" if ours and comp else ""
    print(f"| {preset} {rule} | {cells}{ratio} |")

//! `benches/gpu_count.py` (the kernel count of BENCHMARKS.md) on a profile in Nsight
//! Compute's raw CSV layout: it counts the last complete update between the phase marks,
//! puts each kernel in its phase and kind, converts the time unit, and refuses a profile
//! without marks.

use std::path::Path;
use std::process::Command;

const SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/gpu_count.py");

/// A profile of `updates` updates: per phase 1–9 its marker, then (phase 2 only) a product
/// (named as cuBLASLt names its kernels) of 4 µs and a reduction of 2 µs, (phase 3 only)
/// an optimiser kernel of 3 µs whose name says "sums" (the multi-tensor kernels'), and in
/// every phase an element-wise kernel of 1 µs; the
/// last update has one extra product in phase 1 so that "the last complete update" is
/// told from the others. Times in microseconds (the units row says `usecond`).
fn profile(dir: &Path, updates: usize, marks: bool) -> std::path::PathBuf {
    let mut rows = vec![
        r#""ID","Process ID","Kernel Name","Grid Size","gpu__time_duration.sum""#.to_string(),
        r#""","","","","usecond""#.to_string(),
    ];
    let mut id = 0;
    let mut k = |name: &str, grid: usize, t: f64| {
        rows.push(format!(r#""{id}","1","{name}","({grid}, 1, 1)","{t}""#));
        id += 1;
    };
    for u in 0..updates {
        for phase in 1..=9 {
            if marks {
                k("phase_mark_kernel_f_f32_1", phase, 9.0);
            }
            if phase == 1 && u + 2 == updates {
                k(
                    "nvjet_sm90_tss_256x128_64x4_1x2_h_bz_coopA_bias_NNT",
                    8,
                    4.0,
                );
            }
            if phase == 2 {
                k("Kernel2", 16, 4.0);
                k("reduce_kernel_in_f32_3", 4, 2.0);
            }
            if phase == 3 {
                k("successrl_multi_tensor_square_sums", 64, 3.0);
            }
            k("kernel_binop_c_f32_n_4", 2, 1.0);
        }
    }
    let path = dir.join("profile.csv");
    let mut text = String::from("==PROF== Connected to process 1\n");
    text.push_str(&rows.join("\n"));
    std::fs::write(&path, text + "\n").unwrap();
    path
}

fn run(path: &Path) -> (bool, String) {
    let o = Command::new("python3")
        .arg(SCRIPT)
        .arg(path)
        .arg("--markdown")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr);
    (o.status.success(), text)
}

#[test]
fn the_last_complete_update_is_counted_by_phase_and_kind() {
    let dir = tempfile::tempdir().unwrap();
    let (ok, out) = run(&profile(dir.path(), 3, true));
    assert!(ok, "{out}");
    // The second of three updates (the last complete one) has the extra product: 9
    // element-wise + 2 + 1 + 1 kernels, 9·1 + 4 + 2 + 3 + 4 µs; the marks are not counted,
    // and the multi-tensor kernel is the optimiser's, not a reduction.
    assert!(
        out.contains("kernels per update: 13; kernel time 22.0 us"),
        "{out}"
    );
    assert!(
        out.contains("| critic loss | 2 | 5 | 0 / 0 | 1 / 4 |"),
        "{out}"
    );
    assert!(
        out.contains("| critic backward | 3 | 7 | 0 / 0 | 1 / 4 | 1 / 2 | 1 / 1 |"),
        "{out}"
    );
    assert!(
        out.contains("| critic step | 2 | 4 | 1 / 3 | 0 / 0 | 0 / 0 | 1 / 1 |"),
        "{out}"
    );
    assert!(out.contains("| **all** | **13** | **22** |"), "{out}");
}

#[test]
fn a_profile_without_marks_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (ok, out) = run(&profile(dir.path(), 3, false));
    assert!(!ok, "{out}");
    assert!(out.contains("SUCCESSRL_PHASE_MARKS=1"), "{out}");
}

/// PyTorch's side (`update_torch.py --profile-out`): kernels per update by the same kinds,
/// inductor's fused reductions (`triton_red_`, `triton_per_`) as reductions, a fused
/// LayerNorm backward as LayerNorm (a cast fused into it too), a pointwise `_to_copy` and CubeCL's
/// `cast_element` as casts, fused Adam (`multi_tensor_apply`) as the optimiser.
#[test]
fn pytorchs_kernels_are_tabled_by_the_same_kinds() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("kernels.json");
    let kernels = r#"{"updates": 10, "kernels": [
        {"name": "nvjet_sm90_tst_128x64_64x8_2x1_v_bz_TNT", "launches": 100, "us": 400.0},
        {"name": "triton_per_fused_native_layer_norm_backward_3", "launches": 64, "us": 200.0},
        {"name": "triton_red_fused_sum_7", "launches": 10, "us": 30.5},
        {"name": "void at::native::multi_tensor_apply_kernel<...>", "launches": 6, "us": 50.0},
        {"name": "triton_poi_fused_add_relu_2", "launches": 120, "us": 60.0},
        {"name": "triton_poi_fused__to_copy_4", "launches": 7, "us": 21.0},
        {"name": "cast_element_i_f32_o_bf16_n_4_cac864f1", "launches": 3, "us": 6.0},
        {"name": "triton_red_fused__to_copy_add_native_layer_norm_6", "launches": 2, "us": 9.0}
    ]}"#;
    std::fs::write(&path, kernels).unwrap();
    let o = Command::new("python3")
        .arg(SCRIPT)
        .args(["--torch", path.to_str().unwrap()])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{out}");
    assert!(
        out.contains("pytorch kernels per update: 312; kernel time 776.5 us"),
        "{out}"
    );
    for line in [
        "optimiser              6 kernels      50.0 us",
        "products             100 kernels     400.0 us",
        "layer norm            66 kernels     209.0 us",
        "casts                 10 kernels      27.0 us",
        "reductions            10 kernels      30.5 us",
        "element-wise         120 kernels      60.0 us",
    ] {
        assert!(out.contains(line), "{line} in {out}");
    }
}

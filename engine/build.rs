//! Compiles the Vulkan backend's WGSL compute shaders (`shaders/`) to SPIR-V with naga, one
//! module per variant: a variant is the shader text with `const` values prepended (tile
//! shapes, head sizes, weight format), so each compiles to code specialised for its shape.
//! The words land in `$OUT_DIR/<name>.spv`, which `backend/vulkan/pipelines.rs` embeds.

use std::path::Path;

/// One compiled module: output name, source file, constants prepended to its text.
struct Variant {
    name: String,
    file: &'static str,
    consts: Vec<(&'static str, String)>,
}

fn v(name: impl Into<String>, file: &'static str, consts: &[(&'static str, String)]) -> Variant {
    Variant {
        name: name.into(),
        file,
        consts: consts.to_vec(),
    }
}

fn u(x: u32) -> String {
    format!("{x}u")
}

fn b(x: bool) -> String {
    x.to_string()
}

fn variants() -> Vec<Variant> {
    let mut out = Vec::new();
    for bf16 in [false, true] {
        let w = if bf16 { "bf16" } else { "f32" };
        // Prefill GEMM tiles: 64x64 (4x4 outputs per thread) for large problems, 32x32
        // (2x2) where 64x64 would leave most of a GPU idle.
        for tile in [64u32, 32] {
            out.push(v(
                format!("matmul_{w}_{tile}"),
                "matmul.wgsl",
                &[
                    ("W_BF16", b(bf16)),
                    ("BM", u(tile)),
                    ("BN", u(tile)),
                    ("TM", u(tile / 16)),
                    ("TN", u(tile / 16)),
                    ("A_LEN", u(16 * tile)),
                    ("B_LEN", u(16 * tile)),
                    ("ACC_LEN", u((tile / 16) * (tile / 16))),
                ],
            ));
        }
        // Decode matrix-vector products: up to MR rows share one read of the weights.
        for mr in [1u32, 2, 4, 8] {
            out.push(v(
                format!("matvec_{w}_r{mr}"),
                "matvec.wgsl",
                &[("W_BF16", b(bf16)), ("MR", u(mr)), ("RED_LEN", u(256 * mr))],
            ));
        }
    }
    for name in ["norm", "add", "embed", "gather", "kv_store", "attn_combine"] {
        out.push(v(name, "", &[]));
    }
    // Attention per head size: BQ query rows per workgroup, BK keys per tile, sized so that
    // the tiles stay within 32 KiB of workgroup memory.
    for (dh, bq, bk) in [
        (16u32, 16u32, 32u32),
        (32, 16, 32),
        (64, 16, 32),
        (128, 16, 16),
    ] {
        let ks = dh + 1;
        out.push(v(
            format!("attn_flash_d{dh}"),
            "attn_flash.wgsl",
            &[
                ("DH", u(dh)),
                ("BQ", u(bq)),
                ("BK", u(bk)),
                ("KS", u(ks)),
                ("Q_LEN", u(bq * ks)),
                ("K_LEN", u(bk * ks)),
                ("V_LEN", u(bk * dh)),
                ("S_LEN", u(bq * bk)),
                ("DPT", u(dh * bq / 128)),
            ],
        ));
        let tk = if dh <= 64 { 64 } else { 32 };
        out.push(v(
            format!("attn_split_d{dh}"),
            "attn_split.wgsl",
            &[
                ("DH", u(dh)),
                ("TK", u(tk)),
                ("KS", u(ks)),
                ("K_LEN", u(tk * ks)),
                ("DPT", u(dh.div_ceil(64))),
            ],
        ));
    }
    out
}

fn main() {
    let dir = Path::new("shaders");
    println!("cargo::rerun-if-changed=shaders");
    let out_dir = std::env::var("OUT_DIR").expect("cargo sets OUT_DIR");
    for var in variants() {
        let file = if var.file.is_empty() {
            format!("{}.wgsl", var.name)
        } else {
            var.file.to_string()
        };
        let body = std::fs::read_to_string(dir.join(&file))
            .unwrap_or_else(|e| panic!("reading shaders/{file}: {e}"));
        let mut text = String::new();
        for (k, val) in &var.consts {
            let ty = if val.ends_with('u') { "u32" } else { "bool" };
            text.push_str(&format!("const {k}: {ty} = {val};\n"));
        }
        text.push_str(&body);
        let words = compile(&text).unwrap_or_else(|e| panic!("shader {} ({file}): {e}", var.name));
        let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
        std::fs::write(Path::new(&out_dir).join(format!("{}.spv", var.name)), bytes)
            .expect("writing SPIR-V");
    }
}

fn compile(text: &str) -> Result<Vec<u32>, String> {
    let module = naga::front::wgsl::parse_str(text).map_err(|e| e.emit_to_string(text))?;
    let mut validator = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::IMMEDIATES,
    );
    let info = validator
        .validate(&module)
        .map_err(|e| e.emit_to_string(text))?;
    let options = naga::back::spv::Options {
        // SPIR-V 1.3 is core in Vulkan 1.1, so any 1.2 device takes it.
        lang_version: (1, 3),
        flags: naga::back::spv::WriterFlags::empty(),
        // Every kernel initialises the workgroup memory it reads.
        zero_initialize_workgroup_memory: naga::back::spv::ZeroInitializeWorkgroupMemoryMode::None,
        force_loop_bounding: false,
        // Divisors are sizes the host checks to be non-zero before dispatching.
        emit_int_div_checks: false,
        ..Default::default()
    };
    let pipeline = naga::back::spv::PipelineOptions {
        shader_stage: naga::ShaderStage::Compute,
        entry_point: "main".into(),
    };
    naga::back::spv::write_vec(&module, &info, &options, Some(&pipeline)).map_err(|e| e.to_string())
}

//! Fuzzes the importers: the first byte picks the format, the rest is the file. Every input
//! must import or fail with a typed error, within small limits.
#![no_main]

use libfuzzer_sys::fuzz_target;
use meshpad_mesh::io::{import_bytes, Format, Limits};

const FORMATS: [Format; 5] = [Format::Obj, Format::Ply, Format::Stl, Format::Off, Format::Gltf];

fuzz_target!(|data: &[u8]| {
    let Some((&pick, bytes)) = data.split_first() else {
        return;
    };
    let limits = Limits { max_bytes: 1 << 20, max_vertices: 1 << 16, max_faces: 1 << 16 };
    let _ = import_bytes(bytes, FORMATS[pick as usize % FORMATS.len()], &limits);
});

//! glTF 2.0 export, binary (`.glb`) or JSON with the buffer embedded (`.gltf`), through the
//! `gltf` crate's document types: one node, one indexed triangle primitive with flat normals
//! (optionally texture coordinates) and a default PBR material.

use std::borrow::Cow;
use std::collections::BTreeMap;

use base64::Engine as _;
use gltf::json;
use json::validation::Checked::Valid;
use json::validation::USize64;

use super::surface::{surface, Surface};
use crate::{ExportError, Mesh};

/// A 1 x 1 white PNG: with texture coordinates, the material's base colour texture, so the
/// coordinates are bound to a texture slot (to be replaced by a baked or painted texture)
/// without changing the colour.
const WHITE_PNG: [u8; 69] = [
    0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a, 0x00, 0x00, 0x00, 0x0d, 0x49, 0x48, 0x44, 0x52,
    0x00, 0x00, 0x00, 0x01, 0x00, 0x00, 0x00, 0x01, 0x08, 0x02, 0x00, 0x00, 0x00, 0x90, 0x77, 0x53,
    0xde, 0x00, 0x00, 0x00, 0x0c, 0x49, 0x44, 0x41, 0x54, 0x78, 0xda, 0x63, 0xf8, 0xff, 0xff, 0x3f,
    0x00, 0x05, 0xfe, 0x02, 0xfe, 0x33, 0x12, 0x95, 0x14, 0x00, 0x00, 0x00, 0x00, 0x49, 0x45, 0x4e,
    0x44, 0xae, 0x42, 0x60, 0x82,
];

/// The material every mesh gets: matte light grey, not metallic. Double-sided because a
/// generated mesh's faces are not always wound outwards; a back face is then lit as a front.
fn material(base_color_texture: Option<json::Index<json::Texture>>) -> json::Material {
    json::Material {
        pbr_metallic_roughness: json::material::PbrMetallicRoughness {
            base_color_factor: json::material::PbrBaseColorFactor([0.8, 0.8, 0.8, 1.0]),
            base_color_texture: base_color_texture.map(|index| json::texture::Info {
                index,
                tex_coord: 0,
                extensions: None,
                extras: Default::default(),
            }),
            metallic_factor: json::material::StrengthFactor(0.0),
            roughness_factor: json::material::StrengthFactor(0.9),
            ..Default::default()
        },
        double_sided: true,
        name: Some("meshpad default".into()),
        ..Default::default()
    }
}

fn too_large() -> ExportError {
    ExportError::TooLarge { format: "glTF" }
}

/// The document and its one buffer's bytes; the buffer's `uri` is left to the caller.
fn document(mesh: &Mesh, uv: bool) -> Result<(json::Root, Vec<u8>), ExportError> {
    let mut root = json::Root {
        asset: json::Asset {
            generator: Some("meshpad".into()),
            ..Default::default()
        },
        ..Default::default()
    };
    if mesh.faces().is_empty() {
        // glTF forbids primitives without positions, and the `gltf` crate a scene without
        // nodes: an empty mesh is a document with nothing but its asset.
        return Ok((root, Vec::new()));
    }
    let s = surface(mesh, uv)?;
    let mut bin = buffer_bytes(&s);
    if uv {
        bin.extend(WHITE_PNG);
        // The buffer's length is a multiple of 4 (the GLB chunk is padded to it anyway).
        bin.resize(bin.len().next_multiple_of(4), 0);
    }
    let buffer = root.push(json::Buffer {
        byte_length: USize64::from(bin.len()),
        extensions: None,
        extras: Default::default(),
        name: None,
        uri: None,
    });
    let n = s.positions.len();
    let mut offset = 0usize;
    let mut view = |root: &mut json::Root, len: usize, target: Option<json::buffer::Target>| {
        let v = root.push(json::buffer::View {
            buffer,
            byte_length: USize64::from(len),
            byte_offset: Some(USize64::from(offset)),
            byte_stride: None,
            extensions: None,
            extras: Default::default(),
            name: None,
            target: target.map(Valid),
        });
        offset += len;
        v
    };
    let vertex = Some(json::buffer::Target::ArrayBuffer);
    let positions_view = view(&mut root, 12 * n, vertex);
    let normals_view = view(&mut root, 12 * n, vertex);
    let uvs_view = s.uvs.as_ref().map(|_| view(&mut root, 8 * n, vertex));
    let indices_view = view(
        &mut root,
        12 * s.triangles.len(),
        Some(json::buffer::Target::ElementArrayBuffer),
    );
    let texture = if uv {
        let image_view = view(&mut root, WHITE_PNG.len(), None);
        let image = root.push(json::Image {
            buffer_view: Some(image_view),
            mime_type: Some(json::image::MimeType("image/png".into())),
            name: Some("placeholder".into()),
            uri: None,
            extensions: None,
            extras: Default::default(),
        });
        Some(root.push(json::Texture {
            name: None,
            sampler: None,
            source: image,
            extensions: None,
            extras: Default::default(),
        }))
    } else {
        None
    };

    let (lo, hi) = bounds(&s);
    let accessor = |view, count: usize, component, type_, bounds: Option<([f32; 3], [f32; 3])>| {
        json::Accessor {
            buffer_view: Some(view),
            byte_offset: None,
            count: USize64::from(count),
            component_type: Valid(json::accessor::GenericComponentType(component)),
            extensions: None,
            extras: Default::default(),
            type_: Valid(type_),
            min: bounds.map(|(lo, _)| json::Value::from(lo.to_vec())),
            max: bounds.map(|(_, hi)| json::Value::from(hi.to_vec())),
            name: None,
            normalized: false,
            sparse: None,
        }
    };
    use json::accessor::{ComponentType, Type};
    let positions = root.push(accessor(
        positions_view,
        n,
        ComponentType::F32,
        Type::Vec3,
        Some((lo, hi)),
    ));
    let normals = root.push(accessor(
        normals_view,
        n,
        ComponentType::F32,
        Type::Vec3,
        None,
    ));
    let uvs = uvs_view.map(|v| root.push(accessor(v, n, ComponentType::F32, Type::Vec2, None)));
    let indices = root.push(accessor(
        indices_view,
        3 * s.triangles.len(),
        ComponentType::U32,
        Type::Scalar,
        None,
    ));
    let material = root.push(material(texture));
    let mut attributes = BTreeMap::new();
    attributes.insert(Valid(json::mesh::Semantic::Positions), positions);
    attributes.insert(Valid(json::mesh::Semantic::Normals), normals);
    if let Some(uvs) = uvs {
        attributes.insert(Valid(json::mesh::Semantic::TexCoords(0)), uvs);
    }
    let mesh = root.push(json::Mesh {
        extensions: None,
        extras: Default::default(),
        name: Some("meshpad".into()),
        primitives: vec![json::mesh::Primitive {
            attributes,
            extensions: None,
            extras: Default::default(),
            indices: Some(indices),
            material: Some(material),
            mode: Valid(json::mesh::Mode::Triangles),
            targets: None,
        }],
        weights: None,
    });
    let node = root.push(json::Node {
        mesh: Some(mesh),
        name: Some("meshpad".into()),
        ..Default::default()
    });
    let scene = root.push(json::Scene {
        extensions: None,
        extras: Default::default(),
        name: None,
        nodes: vec![node],
    });
    root.scene = Some(scene);
    Ok((root, bin))
}

/// Positions, normals, texture coordinates and indices, one after the other, little-endian.
/// Every part is a multiple of 4 bytes long, so every view is aligned.
fn buffer_bytes(s: &Surface) -> Vec<u8> {
    let n = s.positions.len();
    let mut bin = Vec::with_capacity(n * 32 + s.triangles.len() * 12);
    for v in s.positions.iter().chain(&s.normals) {
        for c in v.to_array() {
            bin.extend(c.to_le_bytes());
        }
    }
    for t in s.uvs.iter().flatten() {
        for c in t {
            bin.extend(c.to_le_bytes());
        }
    }
    for t in &s.triangles {
        for i in t {
            bin.extend(i.to_le_bytes());
        }
    }
    bin
}

/// The exact bounds of the written positions (the validator checks `min`/`max` exactly).
fn bounds(s: &Surface) -> ([f32; 3], [f32; 3]) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in &s.positions {
        for (k, c) in p.to_array().into_iter().enumerate() {
            lo[k] = lo[k].min(c);
            hi[k] = hi[k].max(c);
        }
    }
    (lo, hi)
}

fn json_bytes(root: &json::Root) -> Result<Vec<u8>, ExportError> {
    // Serialising plain document types into memory does not fail.
    root.to_vec().map_err(|_| too_large())
}

/// Binary glTF.
pub(crate) fn glb(mesh: &Mesh, uv: bool) -> Result<Vec<u8>, ExportError> {
    let (root, bin) = document(mesh, uv)?;
    let json = json_bytes(&root)?;
    // The container's lengths are 32-bit.
    let total = 12 + 8 + json.len().next_multiple_of(4) + 8 + bin.len();
    if u32::try_from(total).is_err() {
        return Err(too_large());
    }
    gltf::binary::Glb {
        header: gltf::binary::Header {
            magic: *b"glTF",
            version: 2,
            // Recomputed by the writer.
            length: 0,
        },
        json: Cow::Owned(json),
        bin: (!bin.is_empty()).then_some(Cow::Owned(bin)),
    }
    .to_vec()
    .map_err(|_| too_large())
}

/// JSON glTF, self-contained: the buffer travels as a base64 `data:` URI.
pub(crate) fn gltf(mesh: &Mesh, uv: bool) -> Result<Vec<u8>, ExportError> {
    let (mut root, bin) = document(mesh, uv)?;
    if let Some(buffer) = root.buffers.first_mut() {
        buffer.uri = Some(format!(
            "data:application/octet-stream;base64,{}",
            base64::engine::general_purpose::STANDARD.encode(&bin)
        ));
    }
    json_bytes(&root)
}

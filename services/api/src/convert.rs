//! Wire messages to the pipeline's types and back.
//!
//! Every `*_from_pb` validates what it reads and names the offending field as the API does
//! (`mesh.indices`, `view.azimuth_deg`, `strokes.keep`), so a malformed request is refused
//! before it reaches a model or a queue. The `*_to_pb` directions are total.

use meshpad_engine::{DecodeStats, FinishReason, RuleKind, SamplingParams};
use meshpad_mesh::{io, Mesh, QuantizedMesh};
use meshpad_pipeline::input::{self, SketchKind};
use meshpad_pipeline::library::{FitScore, Placement, Provenance};
use meshpad_pipeline::{
    AddRequest, Added, CandidateTokens, Deletion, EditOutcome, LibraryPick, Options, OutputFrame,
    PipelineError, PreviewUpdate, SketchHold, Source, Sources, Stage, Stats, Timings,
};
use meshpad_sketch::{Bitmap, Camera, StrokeSet};

use crate::pb;

/// The camera of `view`; `field` names the message when it is missing.
pub fn camera(view: Option<&pb::View>, field: &'static str) -> Result<Camera, PipelineError> {
    let v = view.ok_or_else(|| PipelineError::invalid(field, "is required"))?;
    input::camera(v.azimuth_deg, v.elevation_deg)
}

/// The wire form of a camera.
pub fn view(camera: &Camera) -> pb::View {
    pb::View {
        azimuth_deg: camera.azimuth_deg(),
        elevation_deg: camera.elevation_deg(),
    }
}

/// How a sketch's pixels are read.
pub fn sketch_kind(kind: i32) -> Result<SketchKind, PipelineError> {
    match pb::SketchKind::try_from(kind) {
        Ok(pb::SketchKind::Unspecified | pb::SketchKind::Drawing) => Ok(SketchKind::Drawing),
        Ok(pb::SketchKind::Image) => Ok(SketchKind::Image),
        Err(_) => Err(PipelineError::invalid(
            "sketch.kind",
            format!("{kind} is not a SketchKind"),
        )),
    }
}

/// A client mesh; absent is the empty mesh (the start of a creation).
pub fn mesh(m: Option<&pb::Mesh>, field: &'static str) -> Result<Mesh, PipelineError> {
    match m {
        None => Ok(Mesh::default()),
        Some(m) => input::mesh_from_buffers(&m.positions, &m.indices, field),
    }
}

/// The wire form of a client mesh.
pub fn mesh_pb(mesh: &Mesh) -> pb::Mesh {
    pb::Mesh {
        positions: mesh
            .vertices()
            .iter()
            .flat_map(|v| [v.x, v.y, v.z])
            .collect(),
        indices: mesh.faces().iter().flatten().copied().collect(),
    }
}

/// A grid mesh, which must already be in the grid's canonical form: the vertex order is
/// what per-vertex answers refer to, so a mesh that cleaning would reorder is refused rather
/// than silently renumbered.
pub fn grid(g: Option<&pb::GridMesh>, field: &'static str) -> Result<QuantizedMesh, PipelineError> {
    let Some(g) = g else {
        return Ok(QuantizedMesh::empty());
    };
    if g.vertices.len() % 3 != 0 {
        return Err(PipelineError::invalid(
            field,
            format!("{} vertex bytes is not a multiple of 3", g.vertices.len()),
        ));
    }
    if g.indices.len() % 3 != 0 {
        return Err(PipelineError::invalid(
            field,
            format!("{} indices is not a multiple of 3", g.indices.len()),
        ));
    }
    if g.indices.len() / 3 > input::MAX_INPUT_FACES {
        return Err(PipelineError::invalid(
            field,
            format!("at most {} faces are accepted", input::MAX_INPUT_FACES),
        ));
    }
    let vertices: Vec<[u8; 3]> = g
        .vertices
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    let faces: Vec<[u32; 3]> = g
        .indices
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    let q = QuantizedMesh::from_grid(vertices.clone(), faces.clone())
        .map_err(|e| PipelineError::invalid(field, e.to_string()))?;
    if q.vertices() != vertices.as_slice() || q.faces() != faces.as_slice() {
        return Err(PipelineError::invalid(
            field,
            "is not in canonical grid order (distinct used vertices sorted by z, y, x; \
             sorted non-degenerate faces)",
        ));
    }
    Ok(q)
}

/// The wire form of a grid mesh.
pub fn grid_pb(q: &QuantizedMesh) -> pb::GridMesh {
    pb::GridMesh {
        vertices: q.vertices().iter().flatten().copied().collect(),
        indices: q.faces().iter().flatten().copied().collect(),
    }
}

/// A stroke split at the models' resolution `size`.
pub fn planes(
    p: Option<&pb::StrokePlanes>,
    size: u32,
    field: &'static str,
) -> Result<StrokeSet, PipelineError> {
    let p = p.ok_or_else(|| PipelineError::invalid(field, "is required"))?;
    if (p.width, p.height) != (size, size) {
        return Err(PipelineError::invalid(
            field,
            format!("is {}x{}, the model reads {size}x{size}", p.width, p.height),
        ));
    }
    let plane = |bytes: &[u8]| {
        Bitmap::from_packed(size, size, bytes)
            .map_err(|e| PipelineError::invalid(field, e.to_string()))
    };
    Ok(StrokeSet {
        keep: plane(&p.keep)?,
        edit: plane(&p.edit)?,
    })
}

/// The wire form of a stroke split.
pub fn planes_pb(s: &StrokeSet) -> pb::StrokePlanes {
    let (width, height) = s.dimensions();
    pb::StrokePlanes {
        width,
        height,
        keep: s.keep.pack_bits(),
        edit: s.edit.pack_bits(),
    }
}

/// Seed, candidates, face budget and frame of a public request.
pub fn options(sampling: Option<&pb::Sampling>, output: Option<&pb::OutputOptions>) -> Options {
    let frame = match output.map(|o| o.frame()) {
        Some(pb::Frame::Normalized) => OutputFrame::Normalized,
        _ => OutputFrame::Client,
    };
    Options {
        seed: sampling.map_or(0, |s| s.seed),
        candidates: sampling.and_then(|s| s.candidates).map(|c| c as usize),
        max_faces: sampling.and_then(|s| s.max_faces).map(|m| m as usize),
        frame,
        deletion_rule: None,
        sources: sampling.and_then(|s| sources(s.sources())),
    }
}

/// The pipeline's sources for the wire's (`None`: unspecified, the shipped default).
pub fn sources(s: pb::CandidateSources) -> Option<Sources> {
    match s {
        pb::CandidateSources::Unspecified => None,
        pb::CandidateSources::Both => Some(Sources::Both),
        pb::CandidateSources::Model => Some(Sources::Model),
        pb::CandidateSources::Library => Some(Sources::Library),
    }
}

/// The wire's sources for the pipeline's.
pub fn sources_pb(s: Option<Sources>) -> pb::CandidateSources {
    match s {
        None => pb::CandidateSources::Unspecified,
        Some(Sources::Both) => pb::CandidateSources::Both,
        Some(Sources::Model) => pb::CandidateSources::Model,
        Some(Sources::Library) => pb::CandidateSources::Library,
    }
}

/// The wire form of a result's source.
pub fn source_pb(s: Option<Source>) -> pb::Source {
    match s {
        None => pb::Source::Unspecified,
        Some(Source::Model) => pb::Source::Model,
        Some(Source::Library) => pb::Source::Library,
        Some(Source::LibraryEdit) => pb::Source::LibraryEdit,
    }
}

/// The wire form of the library item a result was made from.
pub fn library_item_pb(p: &LibraryPick) -> pb::LibraryItem {
    pb::LibraryItem {
        path: p.provenance.path.clone(),
        sha256: p.provenance.sha256.clone(),
        licence: p.provenance.licence.clone().unwrap_or_default(),
        index: saturate(p.index),
        scale: p.placement.scale.to_array().to_vec(),
        offset: p.placement.offset.to_array().to_vec(),
        yaw_deg: p.placement.yaw_deg,
        fit_chamfer_1e3: p.fit.chamfer_1e3,
        fit_silhouette_iou: p.fit.silhouette_iou,
        fit_score: p.fit.total,
        match_cd_1e3: p.match_cd_1e3,
    }
}

/// The pipeline's form of a wire library item; `None` when its placement is malformed.
pub fn library_pick(i: &pb::LibraryItem) -> Option<LibraryPick> {
    let v3 = |v: &[f32]| -> Option<meshpad_mesh::Vec3> {
        <[f32; 3]>::try_from(v)
            .ok()
            .map(meshpad_mesh::Vec3::from_array)
    };
    Some(LibraryPick {
        index: i.index as usize,
        provenance: Provenance {
            path: i.path.clone(),
            sha256: i.sha256.clone(),
            licence: (!i.licence.is_empty()).then(|| i.licence.clone()),
        },
        placement: Placement {
            scale: v3(&i.scale)?,
            offset: v3(&i.offset)?,
            yaw_deg: i.yaw_deg,
        },
        fit: FitScore {
            chamfer_1e3: i.fit_chamfer_1e3,
            silhouette_iou: i.fit_silhouette_iou,
            total: i.fit_score,
        },
        match_cd_1e3: i.match_cd_1e3,
    })
}

/// The pipeline's form of a wire source.
pub fn source(s: pb::Source) -> Option<Source> {
    match s {
        pb::Source::Unspecified => None,
        pb::Source::Model => Some(Source::Model),
        pb::Source::Library => Some(Source::Library),
        pb::Source::LibraryEdit => Some(Source::LibraryEdit),
    }
}

/// A deletion rule's name from the wire (`field` names it in the error): `vertex`, `part`, or
/// absent for the shipped rule.
pub fn deletion_rule(
    name: Option<&str>,
    field: &'static str,
) -> Result<Option<RuleKind>, PipelineError> {
    name.map(|n| {
        RuleKind::from_name(n).ok_or_else(|| {
            PipelineError::invalid(field, format!("{n:?} is not one of vertex, part"))
        })
    })
    .transpose()
}

/// The wire form of [`Options`] (the inverse of [`options`], `glb` aside).
pub fn options_pb(o: &Options, glb: bool) -> (pb::Sampling, pb::OutputOptions) {
    let frame = match o.frame {
        OutputFrame::Client => pb::Frame::Client,
        OutputFrame::Normalized => pb::Frame::Normalized,
    };
    (
        pb::Sampling {
            seed: o.seed,
            candidates: o.candidates.map(saturate),
            max_faces: o.max_faces.map(saturate),
            sources: sources_pb(o.sources) as i32,
        },
        pb::OutputOptions {
            frame: frame as i32,
            glb,
        },
    )
}

fn saturate(n: usize) -> u32 {
    u32::try_from(n).unwrap_or(u32::MAX)
}

/// A sketch as PNG with its view.
pub fn sketch_pb(bitmap: &Bitmap, camera: &Camera) -> pb::Sketch {
    pb::Sketch {
        png: StrokeSet::keep_only(bitmap.clone()).to_png(),
        view: Some(view(camera)),
        kind: pb::SketchKind::Drawing as i32,
    }
}

/// The wire form of an operation's outcome; `glb` adds the mesh as a binary glTF file.
pub fn edit_result(out: &EditOutcome, glb: bool) -> Result<pb::EditResult, PipelineError> {
    let s = &out.stats;
    let glb = if glb {
        io::export_bytes(&out.mesh, "glb")?
    } else {
        Vec::new()
    };
    Ok(pb::EditResult {
        mesh: Some(mesh_pb(&out.mesh)),
        glb,
        removed_faces: out.removed_faces.clone(),
        kept_faces: saturate(out.kept_faces),
        vertex_map: out
            .vertex_map
            .iter()
            .map(|v| v.map_or(-1, i64::from))
            .collect(),
        vertex_delete_prob: out.vertex_delete_prob.clone(),
        sketch: Some(sketch_pb(&out.sketch, &out.camera)),
        stats: Some(pb::EditStats {
            faces_in: saturate(s.faces_in),
            faces_removed: saturate(s.faces_removed),
            faces_added: saturate(s.faces_added),
            faces: saturate(s.faces),
            vertices: saturate(s.vertices),
            erased_px: saturate(s.erased_px),
            added_px: saturate(s.added_px),
            tokens: saturate(s.tokens),
            candidates: saturate(s.candidates),
            valid_candidates: saturate(s.valid_candidates),
            chosen: s.chosen.map(saturate),
            first_face_ms: s.first_face_ms,
            sketch_cd_1e3: s.sketch_cd_1e3,
        }),
        timings: out
            .timings
            .stages
            .iter()
            .map(|st| pb::Stage {
                name: st.name.clone(),
                ms: st.ms,
            })
            .collect(),
        source: source_pb(out.source) as i32,
        library_item: out.library_item.as_ref().map(library_item_pb),
    })
}

/// The wire form of a preview update: the progress it carries, then its faces.
pub fn preview_pb(u: &PreviewUpdate) -> [pb::EditEvent; 2] {
    use pb::edit_event::Event;
    [
        pb::EditEvent {
            event: Some(Event::Progress(pb::GenerationProgress {
                faces: saturate(u.generated),
                candidates: saturate(u.candidates),
            })),
        },
        pb::EditEvent {
            event: Some(Event::Faces(pb::PartialFaces {
                candidate: saturate(u.candidate),
                reset: u.reset,
                positions: u
                    .faces
                    .iter()
                    .flatten()
                    .flat_map(|v| [v.x, v.y, v.z])
                    .collect(),
                candidate_faces: saturate(u.candidate_faces),
            })),
        },
    ]
}

/// An operation's outcome from the wire: what a client of the orchestrator gets back, in the
/// pipeline's own type, so a client writes results the way the in-process pipeline does.
pub fn edit_outcome(r: pb::EditResult) -> Result<EditOutcome, PipelineError> {
    let mesh = mesh(r.mesh.as_ref(), "mesh")?;
    let (source, library_item) = (
        source(r.source()),
        r.library_item.as_ref().and_then(library_pick),
    );
    let sk = r
        .sketch
        .ok_or_else(|| PipelineError::invalid("sketch", "is missing"))?;
    let camera = camera(sk.view.as_ref(), "sketch.view")?;
    let limits = meshpad_sketch::ImageLimits::default();
    let (w, _) = meshpad_sketch::png_dimensions(&sk.png, &limits)
        .map_err(|e| PipelineError::invalid("sketch.png", e.to_string()))?;
    let sketch = StrokeSet::from_png(&sk.png, w, &limits)
        .map_err(|e| PipelineError::invalid("sketch.png", e.to_string()))?
        .all();
    let s = r.stats.unwrap_or_default();
    Ok(EditOutcome {
        mesh,
        removed_faces: r.removed_faces,
        kept_faces: r.kept_faces as usize,
        vertex_map: r
            .vertex_map
            .iter()
            .map(|&v| u32::try_from(v).ok())
            .collect(),
        vertex_delete_prob: r.vertex_delete_prob,
        sketch,
        camera,
        stats: Stats {
            faces_in: s.faces_in as usize,
            faces_removed: s.faces_removed as usize,
            faces_added: s.faces_added as usize,
            faces: s.faces as usize,
            vertices: s.vertices as usize,
            erased_px: s.erased_px as usize,
            added_px: s.added_px as usize,
            tokens: s.tokens as usize,
            candidates: s.candidates as usize,
            valid_candidates: s.valid_candidates as usize,
            chosen: s.chosen.map(|c| c as usize),
            sketch_cd_1e3: s.sketch_cd_1e3,
            first_face_ms: s.first_face_ms,
        },
        timings: Timings {
            stages: r
                .timings
                .into_iter()
                .map(|t| Stage {
                    name: t.name,
                    ms: t.ms,
                })
                .collect(),
        },
        source,
        library_item,
    })
}

/// The wire form of one candidate's sampling.
pub fn sampling_pb(p: &SamplingParams) -> pb::CandidateSampling {
    pb::CandidateSampling {
        seed: p.seed,
        temperature: p.temperature,
        top_k: saturate(p.top_k),
        top_p: p.top_p,
    }
}

/// One candidate's sampling, checked.
pub fn sampling(c: &pb::CandidateSampling) -> Result<SamplingParams, PipelineError> {
    let p = SamplingParams {
        temperature: c.temperature,
        top_k: c.top_k as usize,
        // proto3 cannot tell 0 from unset: read as "keep every token".
        top_p: if c.top_p == 0.0 { 1.0 } else { c.top_p },
        seed: c.seed,
    };
    p.validate()
        .map_err(|e| PipelineError::invalid("candidates", e.to_string()))?;
    Ok(p)
}

/// The wire form of a finish reason.
pub fn finish_pb(f: Option<FinishReason>) -> pb::FinishReason {
    match f {
        None => pb::FinishReason::Unspecified,
        Some(FinishReason::Eos) => pb::FinishReason::Eos,
        Some(FinishReason::FaceLimit) => pb::FinishReason::FaceLimit,
        Some(FinishReason::MaxLength) => pb::FinishReason::MaxLength,
        Some(FinishReason::NonFiniteLogits) => pb::FinishReason::NonFinite,
        // A reason newer than this contract: the tokens are still whole.
        Some(_) => pb::FinishReason::Unspecified,
    }
}

/// A finish reason from the wire.
pub fn finish(f: i32) -> Option<FinishReason> {
    match pb::FinishReason::try_from(f).ok()? {
        pb::FinishReason::Unspecified => None,
        pb::FinishReason::Eos => Some(FinishReason::Eos),
        pb::FinishReason::FaceLimit => Some(FinishReason::FaceLimit),
        pb::FinishReason::MaxLength => Some(FinishReason::MaxLength),
        pb::FinishReason::NonFinite => Some(FinishReason::NonFiniteLogits),
    }
}

/// The wire form of decoding totals.
pub fn decode_stats_pb(s: &DecodeStats) -> pb::DecodeStats {
    pb::DecodeStats {
        tokens: saturate(s.tokens),
        steps: saturate(s.steps),
        seconds: s.seconds,
        prefill_seconds: s.prefill_seconds,
        first_face_seconds: s.first_face_seconds,
    }
}

/// Decoding totals from the wire.
pub fn decode_stats(s: Option<&pb::DecodeStats>) -> DecodeStats {
    s.map(|s| DecodeStats {
        tokens: s.tokens as usize,
        steps: s.steps as usize,
        seconds: s.seconds,
        prefill_seconds: s.prefill_seconds,
        first_face_seconds: s.first_face_seconds,
        // Not on the wire: the engine's own breakdown stays with the service.
        ..DecodeStats::default()
    })
    .unwrap_or_default()
}

/// The wire form of an addition request.
pub fn addition_request_pb(r: &AddRequest) -> pb::AdditionRequest {
    pb::AdditionRequest {
        kept: Some(grid_pb(&r.kept)),
        strokes: Some(planes_pb(&r.strokes)),
        view: Some(view(&r.camera)),
        candidates: r.candidates.iter().map(sampling_pb).collect(),
        use_speculator: r.use_speculator,
        max_faces: saturate(r.max_faces),
        min_new_tokens: saturate(r.min_new_tokens),
        silhouette_margin_px: r.hold.margin_px(),
        silhouette_faces: matches!(r.hold, SketchHold::Faces { .. }),
        enough: (r.enough < r.candidates.len()).then(|| saturate(r.enough)),
    }
}

/// Candidates per addition request at most: more is a request error, not a queue of work.
pub const MAX_CANDIDATES: usize = 64;

/// An addition request from the wire, for a model reading `size`-pixel sketches.
pub fn addition_request(r: &pb::AdditionRequest, size: u32) -> Result<AddRequest, PipelineError> {
    if r.candidates.is_empty() {
        return Err(PipelineError::invalid(
            "candidates",
            "at least one is required",
        ));
    }
    if r.candidates.len() > MAX_CANDIDATES {
        return Err(PipelineError::invalid(
            "candidates",
            format!("{} is more than {MAX_CANDIDATES}", r.candidates.len()),
        ));
    }
    if r.max_faces == 0 || r.max_faces as usize > meshpad_pipeline::settings::MAX_FACE_BUDGET {
        return Err(PipelineError::invalid(
            "max_faces",
            format!(
                "{} is outside [1, {}]",
                r.max_faces,
                meshpad_pipeline::settings::MAX_FACE_BUDGET
            ),
        ));
    }
    if r.enough == Some(0) {
        return Err(PipelineError::invalid("enough", "must be at least 1"));
    }
    let hold = match (r.silhouette_margin_px, r.silhouette_faces) {
        (None, _) => SketchHold::Off,
        (Some(margin_px), false) => SketchHold::Silhouette { margin_px },
        (Some(margin_px), true) => SketchHold::Faces { margin_px },
    };
    hold.validate().map_err(|_| {
        PipelineError::invalid(
            "silhouette_margin_px",
            format!("is more than {}", SketchHold::MAX_MARGIN_PX),
        )
    })?;
    Ok(AddRequest {
        kept: grid(r.kept.as_ref(), "kept")?,
        strokes: planes(r.strokes.as_ref(), size, "strokes")?,
        camera: camera(r.view.as_ref(), "view")?,
        candidates: r
            .candidates
            .iter()
            .map(sampling)
            .collect::<Result<_, _>>()?,
        use_speculator: r.use_speculator,
        max_faces: r.max_faces as usize,
        min_new_tokens: r.min_new_tokens as usize,
        hold,
        enough: r
            .enough
            .map_or(r.candidates.len(), |e| (e as usize).min(r.candidates.len())),
    })
}

/// The wire form of an addition's candidates.
pub fn addition_response_pb(a: &Added) -> pb::AdditionResponse {
    pb::AdditionResponse {
        candidates: a
            .candidates
            .iter()
            .map(|c| pb::Candidate {
                tokens: c.tokens.iter().map(|&t| u32::from(t)).collect(),
                finish: finish_pb(c.finish) as i32,
                dropped: c.dropped,
                steps: saturate(c.steps),
            })
            .collect(),
        stats: Some(decode_stats_pb(&a.stats)),
    }
}

/// An addition's candidates from the wire.
pub fn addition_response(r: &pb::AdditionResponse) -> Result<Added, PipelineError> {
    let candidates = r
        .candidates
        .iter()
        .map(|c| {
            let tokens = c
                .tokens
                .iter()
                .map(|&t| {
                    u16::try_from(t).map_err(|_| {
                        PipelineError::invalid("tokens", format!("{t} is not a token"))
                    })
                })
                .collect::<Result<Vec<u16>, _>>()?;
            Ok(CandidateTokens {
                tokens,
                finish: finish(c.finish),
                dropped: c.dropped,
                steps: c.steps as usize,
            })
        })
        .collect::<Result<Vec<_>, PipelineError>>()?;
    let stats = decode_stats(r.stats.as_ref());
    Ok(Added {
        candidates,
        // The service's totals are the request's own.
        steps: stats.steps,
        stats,
    })
}

/// The wire form of a deletion request.
pub fn deletion_request_pb(
    mesh: &QuantizedMesh,
    strokes: &StrokeSet,
    camera: &Camera,
    rule: RuleKind,
) -> pb::DeletionRequest {
    pb::DeletionRequest {
        mesh: Some(grid_pb(mesh)),
        strokes: Some(planes_pb(strokes)),
        view: Some(view(camera)),
        rule: Some(rule.name().to_owned()),
    }
}

/// The wire form of a deletion's answer for `mesh`.
pub fn deletion_response_pb(mesh: &QuantizedMesh, d: &Deletion) -> pb::DeletionResponse {
    let keep: Vec<bool> = d.face_deleted.iter().map(|&x| !x).collect();
    let kept = mesh.select_faces(&keep);
    pb::DeletionResponse {
        kept: Some(grid_pb(&kept)),
        removed_faces: d
            .face_deleted
            .iter()
            .enumerate()
            .filter(|(_, &x)| x)
            .map(|(i, _)| saturate(i))
            .collect(),
        vertex_prob: d.vertex_prob.clone(),
        vertex_deleted: d.vertex_deleted.clone(),
        vertex_hidden: d.vertex_hidden.clone(),
    }
}

/// A deletion's answer from the wire, checked against the request's mesh.
pub fn deletion_response(
    r: &pb::DeletionResponse,
    mesh: &QuantizedMesh,
) -> Result<Deletion, PipelineError> {
    let (nv, nf) = (mesh.vertices().len(), mesh.faces().len());
    if r.vertex_prob.len() != nv || r.vertex_deleted.len() != nv {
        return Err(PipelineError::invalid(
            "vertex_prob",
            format!(
                "{} probabilities and {} flags for {nv} vertices",
                r.vertex_prob.len(),
                r.vertex_deleted.len()
            ),
        ));
    }
    if r.vertex_hidden.len() != nv {
        return Err(PipelineError::invalid(
            "vertex_hidden",
            format!("{} flags for {nv} vertices", r.vertex_hidden.len()),
        ));
    }
    let mut face_deleted = vec![false; nf];
    for &f in &r.removed_faces {
        *face_deleted.get_mut(f as usize).ok_or_else(|| {
            PipelineError::invalid("removed_faces", format!("{f} is not a face of {nf}"))
        })? = true;
    }
    Ok(Deletion {
        vertex_prob: r.vertex_prob.clone(),
        vertex_hidden: r.vertex_hidden.clone(),
        vertex_deleted: r.vertex_deleted.clone(),
        face_deleted,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    fn tetra() -> Mesh {
        Mesh::new(
            vec![
                Vec3::new(0.0, 0.0, 0.0),
                Vec3::new(1.0, 0.0, 0.0),
                Vec3::new(0.0, 1.0, 0.0),
                Vec3::new(0.0, 0.0, 1.0),
            ],
            vec![[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]],
        )
        .unwrap()
    }

    #[test]
    fn meshes_round_trip_exactly() {
        let m = tetra();
        assert_eq!(mesh(Some(&mesh_pb(&m)), "mesh").unwrap(), m);
        let q = QuantizedMesh::from_mesh(&m);
        assert_eq!(grid(Some(&grid_pb(&q)), "kept").unwrap(), q);
    }

    #[test]
    fn grid_meshes_out_of_canonical_order_are_refused() {
        let q = QuantizedMesh::from_mesh(&tetra());
        let mut g = grid_pb(&q);
        g.indices.swap(2, 5);
        let e = grid(Some(&g), "kept").unwrap_err();
        assert!(
            matches!(e, PipelineError::InvalidArgument { field: "kept", .. }),
            "{e}"
        );
        g = grid_pb(&q);
        g.vertices.push(1);
        assert!(grid(Some(&g), "kept").is_err());
        g = grid_pb(&q);
        g.indices[0] = 99;
        assert!(grid(Some(&g), "kept").is_err());
    }

    #[test]
    fn bad_buffers_name_their_field() {
        let bad = pb::Mesh {
            positions: vec![0.0, f32::NAN, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            indices: vec![0, 1, 2],
        };
        assert!(mesh(Some(&bad), "mesh").is_err());
        let oob = pb::Mesh {
            positions: vec![0.0; 9],
            indices: vec![0, 1, 7],
        };
        assert!(matches!(
            mesh(Some(&oob), "mesh"),
            Err(PipelineError::InvalidArgument { field: "mesh", .. })
        ));
        let far = pb::View {
            azimuth_deg: 120.0,
            elevation_deg: 10.0,
        };
        assert!(matches!(
            camera(Some(&far), "view"),
            Err(PipelineError::InvalidArgument {
                field: "view.azimuth_deg",
                ..
            })
        ));
        assert!(camera(None, "view").is_err());
    }

    #[test]
    fn addition_requests_round_trip() {
        let mut keep = Bitmap::new(8, 8);
        keep.set(1, 2, true);
        let mut edit = Bitmap::new(8, 8);
        edit.set(5, 5, true);
        let req = AddRequest {
            kept: QuantizedMesh::from_mesh(&tetra()),
            strokes: StrokeSet { keep, edit },
            camera: Camera::new(30.0, 20.0).unwrap(),
            candidates: vec![
                SamplingParams {
                    temperature: 0.8,
                    top_k: 8,
                    top_p: 1.0,
                    seed: 7,
                };
                3
            ],
            use_speculator: true,
            max_faces: 100,
            min_new_tokens: 9,
            hold: SketchHold::Faces { margin_px: 3 },
            enough: 2,
        };
        let back = addition_request(&addition_request_pb(&req), 8).unwrap();
        assert_eq!(back.hold, req.hold);
        assert_eq!(back.kept, req.kept);
        assert_eq!(back.strokes, req.strokes);
        assert_eq!(back.camera, req.camera);
        assert_eq!(back.candidates, req.candidates);
        assert_eq!((back.max_faces, back.min_new_tokens), (100, 9));
        assert_eq!(back.enough, 2);
        let every = AddRequest {
            enough: 3,
            ..req.clone()
        };
        assert_eq!(addition_request_pb(&every).enough, None);
        assert_eq!(
            addition_request(&addition_request_pb(&every), 8)
                .unwrap()
                .enough,
            3
        );
        let mut nothing = addition_request_pb(&req);
        nothing.enough = Some(0);
        assert!(matches!(
            addition_request(&nothing, 8),
            Err(PipelineError::InvalidArgument {
                field: "enough",
                ..
            })
        ));
        assert!(addition_request(&addition_request_pb(&req), 16).is_err());
        let mut none = addition_request_pb(&req);
        none.candidates.clear();
        assert!(addition_request(&none, 8).is_err());
        let mut wide = addition_request_pb(&req);
        wide.silhouette_margin_px = Some(SketchHold::MAX_MARGIN_PX + 1);
        assert!(matches!(
            addition_request(&wide, 8),
            Err(PipelineError::InvalidArgument {
                field: "silhouette_margin_px",
                ..
            })
        ));
        wide.silhouette_margin_px = None;
        assert_eq!(addition_request(&wide, 8).unwrap().hold, SketchHold::Off);
    }
}

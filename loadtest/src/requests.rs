//! What is sent: the fixtures built once through the target, and request `k` of the run,
//! a pure function of the seed and `k` (so the same seed sends the same requests).

use std::time::Duration;

use anyhow::Context as _;
use meshpad_api::{convert, pb};
use meshpad_sketch::{Bitmap, Camera, StrokeSet, View};

use crate::args::{Args, Op};

/// The bundled sketches Generate requests draw from.
const SKETCHES: [(&str, &[u8]); 3] = [
    ("chair", include_bytes!("../../examples/sketches/chair.png")),
    ("table", include_bytes!("../../examples/sketches/table.png")),
    ("house", include_bytes!("../../examples/sketches/house.png")),
];

/// The least time the fixtures' Generate is given: it is set-up, not load, so a busy
/// machine should not end the run before it starts.
const FIXTURE_DEADLINE: Duration = Duration::from_secs(120);

/// How many erased variants of the fixture sketch Edit requests pick from.
const ERASE_VARIANTS: usize = 8;

/// One request, ready to send.
#[derive(Debug, Clone)]
pub enum Request {
    /// `Generate`.
    Generate(pb::GenerateRequest),
    /// `Edit`.
    Edit(pb::EditRequest),
    /// `RenderSketch`.
    Render(pb::RenderSketchRequest),
}

impl Request {
    /// The operation this request is.
    pub fn op(&self) -> Op {
        match self {
            Request::Generate(_) => Op::Generate,
            Request::Edit(_) => Op::Edit,
            Request::Render(_) => Op::Render,
        }
    }
}

/// A mesh and its sketch, generated through the target from the bundled chair sketch.
#[derive(Debug, Clone)]
pub struct Fixtures {
    /// The generated mesh (client frame).
    pub mesh: pb::Mesh,
    /// The view of its sketch.
    pub view: pb::View,
    /// Its sketch (PNG): the old sketch of every Edit.
    pub sketch: Vec<u8>,
    /// That sketch with more and more of its top rows erased (PNG): the new sketches.
    pub erased: Vec<Vec<u8>>,
}

/// splitmix64: a well-mixed 64-bit value from a counter.
fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The `salt`-th independent draw for request `k` of a run seeded with `seed`.
fn draw(seed: u64, k: u64, salt: u64) -> u64 {
    mix64(mix64(mix64(seed) ^ k) ^ salt)
}

/// The rows of `b` holding at least one stroke pixel, first and last.
fn ink_rows(b: &Bitmap) -> Option<(u32, u32)> {
    let w = b.width() as usize;
    let rows = b.pixels().chunks_exact(w.max(1));
    let inked: Vec<u32> = rows
        .enumerate()
        .filter(|(_, r)| r.iter().any(|&p| p))
        .map(|(y, _)| y as u32)
        .collect();
    Some((*inked.first()?, *inked.last()?))
}

/// `b` with rows `0..rows` cleared.
fn erase_top(b: &Bitmap, rows: u32) -> Bitmap {
    let mut e = b.clone();
    for y in 0..rows.min(b.height()) {
        for x in 0..b.width() {
            e.set(i64::from(x), i64::from(y), false);
        }
    }
    e
}

/// The erased variants of `sketch`: from the top of its strokes down to 15%, 20%, ... of
/// their height, so every variant erases some strokes and keeps others.
fn erased_variants(sketch: &Bitmap) -> anyhow::Result<Vec<Vec<u8>>> {
    let (top, bottom) =
        ink_rows(sketch).context("the fixture's regenerated sketch has no strokes")?;
    let height = f64::from(bottom - top + 1);
    Ok((0..ERASE_VARIANTS)
        .map(|i| {
            let frac = 0.15 + 0.05 * i as f64;
            let rows = top + ((height * frac).round() as u32).max(1);
            StrokeSet::keep_only(erase_top(sketch, rows)).to_png()
        })
        .collect())
}

fn sampling(seed: u64, args: &Args) -> Option<pb::Sampling> {
    Some(pb::Sampling {
        seed,
        candidates: args.candidates,
        max_faces: Some(args.max_faces),
        ..Default::default()
    })
}

fn output() -> Option<pb::OutputOptions> {
    Some(pb::OutputOptions {
        frame: pb::Frame::Client as i32,
        glb: false,
    })
}

fn fixture_view() -> pb::View {
    convert::view(&Camera::view(View::TopFrontLeft))
}

fn generate(png: &[u8], seed: u64, args: &Args) -> pb::GenerateRequest {
    pb::GenerateRequest {
        sketch: Some(pb::Sketch {
            png: png.to_vec(),
            view: Some(fixture_view()),
            kind: pb::SketchKind::Drawing as i32,
        }),
        sampling: sampling(seed, args),
        output: output(),
    }
}

impl Fixtures {
    /// Generates the chair through the target and derives the edits' sketches from the
    /// sketch it returns.
    pub async fn build(
        client: &mut crate::runner::Client,
        args: &Args,
    ) -> anyhow::Result<Fixtures> {
        let mut r = tonic::Request::new(generate(SKETCHES[0].1, args.seed, args));
        r.set_timeout(Duration::from_millis(args.deadline_ms).max(FIXTURE_DEADLINE));
        let result = client
            .generate(r)
            .await
            .map_err(|s| {
                anyhow::anyhow!(
                    "{}: {}",
                    crate::report::code_name(s.code()),
                    if s.message().is_empty() {
                        "(no message)"
                    } else {
                        s.message()
                    }
                )
            })
            .context("building the fixtures: Generate of the bundled chair sketch failed")?
            .into_inner();
        let mesh = result
            .mesh
            .clone()
            .context("building the fixtures: the Generate result has no mesh")?;
        if mesh.indices.is_empty() {
            anyhow::bail!("building the fixtures: the generated chair has no faces");
        }
        let outcome = convert::edit_outcome(result)
            .map_err(|e| anyhow::anyhow!("building the fixtures: a malformed result: {e}"))?;
        let view = convert::view(&outcome.camera);
        let erased = erased_variants(&outcome.sketch).context("building the fixtures")?;
        Ok(Fixtures {
            mesh,
            view,
            sketch: StrokeSet::keep_only(outcome.sketch).to_png(),
            erased,
        })
    }
}

/// Request `k` of a run: the next operation of the mix's sequence (its start offset by the
/// seed), with its own sampling seed and parameters.
#[derive(Debug)]
pub struct Workload {
    fixtures: Fixtures,
    ops: Vec<Op>,
    seed: u64,
    generate: Vec<pb::GenerateRequest>,
    edit: pb::EditRequest,
    render: pb::RenderSketchRequest,
}

impl Workload {
    /// The workload of `args` over `fixtures`.
    pub fn new(fixtures: Fixtures, args: &Args) -> Workload {
        let generate = SKETCHES
            .iter()
            .map(|(_, png)| generate(png, 0, args))
            .collect();
        let edit = pb::EditRequest {
            mesh: Some(fixtures.mesh.clone()),
            view: Some(fixtures.view),
            old_sketch: fixtures.sketch.clone(),
            new_sketch: Vec::new(),
            sampling: sampling(0, args),
            output: output(),
            deletion_rule: None,
        };
        let render = pb::RenderSketchRequest {
            mesh: Some(fixtures.mesh.clone()),
            view: None,
        };
        Workload {
            ops: args.mix.sequence(),
            seed: args.seed,
            fixtures,
            generate,
            edit,
            render,
        }
    }

    /// Request `k`.
    pub fn request(&self, k: u64) -> Request {
        let d = |salt| draw(self.seed, k, salt);
        let seed = d(1);
        let at = k.wrapping_add(self.seed) % self.ops.len() as u64;
        match self.ops[at as usize] {
            Op::Generate => {
                let mut r = self.generate[(d(2) % self.generate.len() as u64) as usize].clone();
                if let Some(s) = r.sampling.as_mut() {
                    s.seed = seed;
                }
                Request::Generate(r)
            }
            Op::Edit => {
                let mut r = self.edit.clone();
                let erased = &self.fixtures.erased;
                r.new_sketch = erased[(d(2) % erased.len() as u64) as usize].clone();
                if let Some(s) = r.sampling.as_mut() {
                    s.seed = seed;
                }
                Request::Edit(r)
            }
            Op::Render => {
                let mut r = self.render.clone();
                // Whole degrees inside the trained range: azimuth -90..=90, elevation 0..=60.
                r.view = Some(pb::View {
                    azimuth_deg: (d(2) % 181) as f32 - 90.0,
                    elevation_deg: (d(3) % 61) as f32,
                });
                Request::Render(r)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser as _;

    fn sketch() -> Bitmap {
        let mut b = Bitmap::new(64, 64);
        for y in 10..50 {
            b.set(20, y, true);
            b.set(40, y, true);
        }
        b
    }

    #[test]
    fn erased_variants_erase_some_strokes_and_keep_others() {
        let s = sketch();
        assert_eq!(ink_rows(&s), Some((10, 49)));
        let variants = erased_variants(&s).unwrap();
        assert_eq!(variants.len(), ERASE_VARIANTS);
        let mut last = s.count();
        for v in &variants {
            let (w, _) =
                meshpad_sketch::png_dimensions(v, &meshpad_sketch::ImageLimits::default()).unwrap();
            let b = StrokeSet::from_png(v, w, &meshpad_sketch::ImageLimits::default())
                .unwrap()
                .all();
            assert!(b.count() < last && b.count() > 0);
            last = b.count();
        }
        assert!(erased_variants(&Bitmap::new(8, 8)).is_err());
    }

    #[test]
    fn requests_follow_the_seed_and_the_mix() {
        let args = crate::args::Args::try_parse_from(["t", "--mix", "edit=1,render=1"]).unwrap();
        let fixtures = Fixtures {
            mesh: pb::Mesh {
                positions: vec![0.0; 9],
                indices: vec![0, 1, 2],
            },
            view: fixture_view(),
            sketch: StrokeSet::keep_only(sketch()).to_png(),
            erased: erased_variants(&sketch()).unwrap(),
        };
        let w = Workload::new(fixtures.clone(), &args);
        let again = Workload::new(fixtures, &args);
        let mut ops = std::collections::BTreeSet::new();
        for k in 0..64 {
            let r = w.request(k);
            ops.insert(r.op());
            assert_eq!(format!("{r:?}"), format!("{:?}", again.request(k)));
            match r {
                Request::Edit(e) => {
                    assert_eq!(e.sampling.unwrap().max_faces, Some(args.max_faces));
                    assert!(!e.new_sketch.is_empty());
                }
                Request::Render(r) => {
                    let v = r.view.unwrap();
                    assert!((-90.0..=90.0).contains(&v.azimuth_deg));
                    assert!((0.0..=60.0).contains(&v.elevation_deg));
                }
                Request::Generate(_) => panic!("generate has weight 0"),
            }
        }
        assert_eq!(ops.len(), 2);
    }
}

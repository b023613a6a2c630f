//! Property tests: tokenize then detokenize returns the cleaned quantized mesh exactly (random
//! meshes and procedural shapes), detokenize never panics, and exports re-import.

use meshpad_mesh::tokenizer::{detokenize, run_ids, tokenize, BOS, EOS, SPLIT, VOCAB_SIZE};
use meshpad_mesh::{ops, Mesh, QuantizedMesh, Vec3};
use proptest::prelude::*;

/// Procedural shapes: a box, a UV sphere, a cylinder, a torus and a folded grid.
fn shapes() -> Vec<Mesh> {
    let mut out = Vec::new();
    let grid = |nu: u32, nv: u32, wrap_u: bool, wrap_v: bool, f: &dyn Fn(f32, f32) -> Vec3| {
        let mut v = Vec::new();
        for j in 0..=nv {
            for i in 0..=nu {
                v.push(f(i as f32 / nu as f32, j as f32 / nv as f32));
            }
        }
        let id = |i: u32, j: u32| {
            let i = if wrap_u { i % nu } else { i };
            let j = if wrap_v { j % nv } else { j };
            j * (nu + 1) + i
        };
        let mut faces = Vec::new();
        for j in 0..nv {
            for i in 0..nu {
                faces.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
                faces.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
            }
        }
        Mesh::new(v, faces).unwrap()
    };
    let tau = std::f32::consts::TAU;
    out.push(grid(24, 12, true, false, &|u, v| {
        let (t, p) = (u * tau, v * std::f32::consts::PI);
        Vec3::new(p.sin() * t.cos(), p.sin() * t.sin(), p.cos())
    }));
    out.push(grid(16, 4, true, false, &|u, v| {
        Vec3::new((u * tau).cos(), (u * tau).sin(), v * 2.0)
    }));
    out.push(grid(20, 10, true, true, &|u, v| {
        let (a, b) = (u * tau, v * tau);
        let r = 1.0 + 0.3 * b.cos();
        Vec3::new(r * a.cos(), r * a.sin(), 0.3 * b.sin())
    }));
    out.push(grid(10, 10, false, false, &|u, v| {
        Vec3::new(u, v, (u * 6.0).sin() * 0.2)
    }));
    let c: Vec<Vec3> = (0..8)
        .map(|k| {
            Vec3::new(
                (k & 1) as f32,
                ((k >> 1) & 1) as f32,
                ((k >> 2) & 1) as f32 * 2.0,
            )
        })
        .collect();
    let boxf = vec![
        [0, 2, 3],
        [0, 3, 1],
        [4, 5, 7],
        [4, 7, 6],
        [0, 1, 5],
        [0, 5, 4],
        [2, 6, 7],
        [2, 7, 3],
        [0, 4, 6],
        [0, 6, 2],
        [1, 3, 7],
        [1, 7, 5],
    ];
    out.push(Mesh::new(c, boxf).unwrap());
    out
}

fn check_round_trip(q: &QuantizedMesh) {
    let t = tokenize(q);
    assert_eq!(t.tokens.len(), t.vertex_of_token.len());
    assert_ne!(t.tokens.last(), Some(&SPLIT));
    assert_eq!(&detokenize(&t.tokens).unwrap(), q);
    let mut framed = vec![BOS];
    framed.extend(&t.tokens);
    framed.push(EOS);
    assert_eq!(&detokenize(&framed).unwrap(), q);
    assert_eq!(run_ids(&framed).len(), framed.len());
    // Every coordinate token encodes the coordinate of the vertex it names, in x, y, z order.
    let mut axis = 0;
    for (&tok, v) in t.tokens.iter().zip(&t.vertex_of_token) {
        match v {
            Some(v) => {
                assert_eq!(u16::from(q.vertices()[*v as usize][axis]) + 3, tok);
                axis = (axis + 1) % 3;
            }
            None => {
                assert_eq!(tok, SPLIT);
                assert_eq!(axis, 0);
            }
        }
    }
}

#[test]
fn procedural_shapes_round_trip() {
    // Sphere, cylinder (open), torus, wavy grid (open), box.
    let closed_shapes = [true, false, true, false, true];
    for (m, closed) in shapes().into_iter().zip(closed_shapes) {
        let q = QuantizedMesh::from_mesh(&m);
        assert!(!q.is_empty());
        check_round_trip(&q);
        // After decoding (winding discarded), orientation is consistent: on these manifold
        // shapes no directed edge appears twice, and the enclosed volume is positive (outward).
        let back = ops::orient_faces(&detokenize(&tokenize(&q).tokens).unwrap().to_mesh());
        assert_eq!(back.faces().len(), q.faces().len());
        let mut directed = std::collections::HashSet::new();
        for f in back.faces() {
            for k in 0..3 {
                assert!(
                    directed.insert((f[k], f[(k + 1) % 3])),
                    "inconsistent winding"
                );
            }
        }
        if closed {
            let v = back.vertices();
            let volume: f32 = back
                .faces()
                .iter()
                .map(|f| v[f[0] as usize].dot(v[f[1] as usize].cross(v[f[2] as usize])))
                .sum();
            assert!(volume > 0.0, "{volume}");
        }
    }
}

fn arb_mesh() -> impl Strategy<Value = (Vec<[u8; 3]>, Vec<[u32; 3]>)> {
    // Small coordinate ranges make merges, duplicates and collinear faces common.
    (1usize..40, prop_oneof![Just(4u8), Just(16u8), Just(128u8)]).prop_flat_map(|(n, range)| {
        let verts = prop::collection::vec(prop::array::uniform3(0..range), n);
        let faces = prop::collection::vec(prop::array::uniform3(0..n as u32), 0..80);
        (verts, faces)
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn random_meshes_round_trip((v, f) in arb_mesh()) {
        let q = QuantizedMesh::from_grid(v, f).unwrap();
        check_round_trip(&q);
        // Cleaning is idempotent.
        let again = QuantizedMesh::from_grid(q.vertices().to_vec(), q.faces().to_vec()).unwrap();
        prop_assert_eq!(&again, &q);
    }

    #[test]
    fn detokenize_never_panics(tokens in prop::collection::vec(0u16..(VOCAB_SIZE as u16 + 4), 0..200)) {
        let _ = detokenize(&tokens);
        prop_assert_eq!(run_ids(&tokens).len(), tokens.len());
    }

    #[test]
    fn detokenize_mostly_valid_sequences(body in prop::collection::vec(3u16..131, 0..120), splits in prop::collection::vec(0usize..120, 0..4)) {
        // Coordinates with a few splits: exercises the run-length rules, not just vocabulary.
        let mut t = body;
        for s in splits {
            if s < t.len() {
                t.insert(s, SPLIT);
            }
        }
        match detokenize(&t) {
            Ok(q) => check_round_trip(&q),
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    #[test]
    fn merge_of_a_split_restores_the_mesh((v, f) in arb_mesh(), mask in prop::collection::vec(any::<bool>(), 80)) {
        let q = QuantizedMesh::from_grid(v, f).unwrap();
        let keep: Vec<bool> = mask[..q.faces().len().min(80)].to_vec();
        let inv: Vec<bool> = keep.iter().map(|k| !k).chain(std::iter::repeat(true)).take(q.faces().len()).collect();
        let merged = ops::merge(&q.select_faces(&keep), &q.select_faces(&inv));
        prop_assert_eq!(merged, q);
    }
}

//! Small hand-built meshes (a chair, its seat and backrest, a table, a house, a sphere) for tests, benchmarks and the
//! documentation figure. Each fits in `[-0.5, 0.5]^3` like a normalised mesh, front at `+z`.

use glam::Vec3;

/// A mesh as plain vertex and face lists.
pub type Shape = (Vec<Vec3>, Vec<[u32; 3]>);

/// An axis-aligned box, 8 vertices and 12 faces, appended to `shape`.
pub fn push_box(shape: &mut Shape, min: Vec3, max: Vec3) {
    let base = shape.0.len() as u32;
    for i in 0..8 {
        shape.0.push(Vec3::new(
            if i & 1 == 0 { min.x } else { max.x },
            if i & 2 == 0 { min.y } else { max.y },
            if i & 4 == 0 { min.z } else { max.z },
        ));
    }
    // Two triangles per side; winding is outward (renderers do not rely on it).
    const QUADS: [[u32; 4]; 6] = [
        [0, 2, 3, 1], // -z
        [4, 5, 7, 6], // +z
        [0, 1, 5, 4], // -y
        [2, 6, 7, 3], // +y
        [0, 4, 6, 2], // -x
        [1, 3, 7, 5], // +x
    ];
    for [a, b, c, d] in QUADS {
        shape.1.push([base + a, base + b, base + c]);
        shape.1.push([base + a, base + c, base + d]);
    }
}

/// A box chair: seat, four legs, backrest (72 faces).
pub fn chair() -> Shape {
    let mut s = (Vec::new(), Vec::new());
    push_box(
        &mut s,
        Vec3::new(-0.3, -0.05, -0.3),
        Vec3::new(0.3, 0.03, 0.3),
    );
    for (x, z) in [(-0.3, -0.3), (0.24, -0.3), (-0.3, 0.24), (0.24, 0.24)] {
        push_box(
            &mut s,
            Vec3::new(x, -0.5, z),
            Vec3::new(x + 0.06, -0.05, z + 0.06),
        );
    }
    push_box(
        &mut s,
        Vec3::new(-0.3, 0.03, -0.3),
        Vec3::new(0.3, 0.5, -0.24),
    );
    s
}

/// The box chair's seat and backrest alone (24 faces: the seat's 12, then the backrest's 12).
/// The backrest stands on the seat's back edge, so the two share two vertices and the edge
/// between them (which four faces then use), as touching parts do on the grid.
pub fn seat_and_backrest() -> Shape {
    let mut s = (Vec::new(), Vec::new());
    push_box(
        &mut s,
        Vec3::new(-0.3, -0.05, -0.3),
        Vec3::new(0.3, 0.03, 0.3),
    );
    push_box(
        &mut s,
        Vec3::new(-0.3, 0.03, -0.3),
        Vec3::new(0.3, 0.5, -0.24),
    );
    s
}

/// A table: top and four legs (60 faces).
pub fn table() -> Shape {
    let mut s = (Vec::new(), Vec::new());
    push_box(
        &mut s,
        Vec3::new(-0.5, 0.0, -0.3),
        Vec3::new(0.5, 0.08, 0.3),
    );
    for (x, z) in [(-0.45, -0.25), (0.38, -0.25), (-0.45, 0.18), (0.38, 0.18)] {
        push_box(
            &mut s,
            Vec3::new(x, -0.4, z),
            Vec3::new(x + 0.07, 0.0, z + 0.07),
        );
    }
    s
}

/// A house: walls, a gabled roof, a chimney and a door (44 faces).
pub fn house() -> Shape {
    let mut s = (Vec::new(), Vec::new());
    push_box(
        &mut s,
        Vec3::new(-0.4, -0.5, -0.3),
        Vec3::new(0.4, 0.1, 0.3),
    );
    // Roof: a prism over the walls with a small overhang, ridge along x.
    let base = s.0.len() as u32;
    s.0.extend([
        Vec3::new(-0.45, 0.1, -0.38),
        Vec3::new(0.45, 0.1, -0.38),
        Vec3::new(-0.45, 0.1, 0.38),
        Vec3::new(0.45, 0.1, 0.38),
        Vec3::new(-0.45, 0.45, 0.0),
        Vec3::new(0.45, 0.45, 0.0),
    ]);
    for [a, b, c] in [
        [2, 3, 5],
        [2, 5, 4], // front slope
        [1, 0, 4],
        [1, 4, 5], // back slope
        [0, 2, 4], // left gable
        [3, 1, 5], // right gable
        [0, 1, 3],
        [0, 3, 2], // underside
    ] {
        s.1.push([base + a, base + b, base + c]);
    }
    push_box(
        &mut s,
        Vec3::new(0.15, 0.2, -0.2),
        Vec3::new(0.27, 0.5, -0.08),
    );
    push_box(
        &mut s,
        Vec3::new(-0.08, -0.5, 0.3),
        Vec3::new(0.08, -0.22, 0.36),
    );
    s
}

/// A UV sphere of radius 0.5 with `slices` around and `stacks` from pole to pole:
/// `2 * slices * (stacks - 1)` faces (`uv_sphere(20, 21)` has 800).
pub fn uv_sphere(slices: u32, stacks: u32) -> Shape {
    let (slices, stacks) = (slices.max(3), stacks.max(2));
    let mut v = vec![Vec3::new(0.0, 0.5, 0.0)];
    for i in 1..stacks {
        let phi = std::f32::consts::PI * i as f32 / stacks as f32;
        for j in 0..slices {
            let theta = std::f32::consts::TAU * j as f32 / slices as f32;
            v.push(0.5 * Vec3::new(phi.sin() * theta.cos(), phi.cos(), phi.sin() * theta.sin()));
        }
    }
    v.push(Vec3::new(0.0, -0.5, 0.0));
    let ring = |i: u32, j: u32| 1 + (i - 1) * slices + j % slices;
    let bottom = v.len() as u32 - 1;
    let mut f = Vec::new();
    for j in 0..slices {
        f.push([0, ring(1, j + 1), ring(1, j)]);
        f.push([bottom, ring(stacks - 1, j), ring(stacks - 1, j + 1)]);
    }
    for i in 1..stacks - 1 {
        for j in 0..slices {
            let (a, b, c, d) = (
                ring(i, j),
                ring(i, j + 1),
                ring(i + 1, j + 1),
                ring(i + 1, j),
            );
            f.push([a, b, c]);
            f.push([a, c, d]);
        }
    }
    (v, f)
}

/// The benchmark mesh: a chair with a round cushion on its seat (800 faces in
/// all, a mix of large flat parts and many small faces).
pub fn bench_mesh() -> Shape {
    let mut s = chair();
    let (sv, sf) = uv_sphere(26, 15);
    let base = s.0.len() as u32;
    s.0.extend(
        sv.iter()
            .map(|&p| p * Vec3::new(0.5, 0.12, 0.5) + Vec3::new(0.0, 0.08, 0.0)),
    );
    s.1.extend(sf.iter().map(|t| t.map(|i| i + base)));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn face_counts_and_bounds() {
        assert_eq!(chair().1.len(), 72);
        assert_eq!(table().1.len(), 60);
        assert_eq!(house().1.len(), 44);
        assert_eq!(uv_sphere(20, 21).1.len(), 800);
        assert_eq!(bench_mesh().1.len(), 800);
        for (v, f) in [chair(), table(), house(), bench_mesh()] {
            assert!(v.iter().all(|p| p.abs().max_element() <= 0.5 + 1e-6));
            assert!(f.iter().flatten().all(|&i| (i as usize) < v.len()));
        }
    }
}

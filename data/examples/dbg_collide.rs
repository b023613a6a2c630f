use meshpad_data::shapes::*;
use meshpad_mesh::QuantizedMesh;
use std::collections::HashMap;
fn main() {
    let mut owner: HashMap<Vec<[u8; 3]>, (Split, u64, Vec<&'static str>, f32)> = HashMap::new();
    for &split in Split::ALL {
        let st = seed_range(split).start;
        for seed in st..st + 100 {
            let s = generate_shape(Category::Tower, seed, split).unwrap();
            let q = QuantizedMesh::from_mesh(&s.mesh);
            if let Some(o) = owner.get(q.vertices()) { if o.0 != split { println!("{:?} vs {split} {seed} {:?} {} nv={}", o, s.tags, s.key_unit, q.vertices().len()); } }
            owner.insert(q.vertices().to_vec(), (split, seed, s.tags.clone(), s.key_unit));
        }
    }
}

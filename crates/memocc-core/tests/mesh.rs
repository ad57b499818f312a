//! `Mesh::canonical`: the order `mesh.ply` is written in, which depends only on the mesh.

use memocc_core::tsdf::Mesh;

#[test]
fn a_mesh_in_any_vertex_and_triangle_order_has_one_canonical_form() {
    let positions = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.5], [0.5, 0.5, -1.0]];
    let mesh = Mesh {
        normals: positions.iter().map(|p: &[f32; 3]| [p[0], 0.0, 1.0]).collect(),
        colors: (0..5).map(|i| [i as u8, 9, 200]).collect(),
        positions,
        triangles: vec![[0, 1, 2], [1, 3, 2], [4, 1, 0]],
    };
    // The same mesh with its vertices permuted, its triangles reordered and turned.
    let perm = [3usize, 0, 4, 2, 1]; // new vertex i is old perm[i]
    let mut inverse = [0u32; 5];
    perm.iter().enumerate().for_each(|(new, &old)| inverse[old] = new as u32);
    let shuffled = Mesh {
        positions: perm.iter().map(|&o| mesh.positions[o]).collect(),
        normals: perm.iter().map(|&o| mesh.normals[o]).collect(),
        colors: perm.iter().map(|&o| mesh.colors[o]).collect(),
        triangles: vec![[0, 4, 1].map(|o: usize| inverse[o]), [3, 2, 1].map(|o: usize| inverse[o]), [2, 0, 1].map(|o: usize| inverse[o])],
    };
    assert_ne!(mesh, shuffled);
    let (a, b) = (mesh.canonical(), shuffled.canonical());
    assert_eq!(a, b);
    assert_eq!(a.canonical(), a, "canonical twice is canonical");
    // Windings kept: each canonical triangle is a rotation of an original one.
    let corners = |m: &Mesh, t: &[u32; 3]| t.map(|i| m.positions[i as usize]);
    for t in &a.triangles {
        let c = corners(&a, t);
        assert!(mesh.triangles.iter().any(|o| {
            let oc = corners(&mesh, o);
            (0..3).any(|r| (0..3).all(|k| oc[(k + r) % 3] == c[k]))
        }), "{t:?} is no rotation of an original triangle");
    }
}

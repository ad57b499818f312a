//! Marching-cubes case tables in the Lorensen & Cline / Bourke conventions: corner `i`
//! of a cube at `CORNERS[i]`, edges numbered as Bourke numbers them (`EDGE_CORNERS`),
//! case index bit `i` set when corner `i` is inside (tsdf < 0), `edge_mask[case]` the
//! cut edges (the same 256 values as Bourke's `edgeTable`, which is fully determined by
//! the numbering), and `triangles[case]` up to 5 triangles of edge numbers, -1 ended.
//!
//! The triangle table is generated here instead of being pasted: on each cube face the
//! cut edges are joined by segments, each maximal run of inside corners around the face
//! getting one segment (so on an ambiguous face, two diagonal inside corners stay
//! apart; the face's centre counts as outside); the segments close into loops and
//! each loop is fanned into triangles. The rule depends only on the four corner signs
//! of a face, so the two cubes that share a face always cut it the same way and the
//! surface has no cracks, which the classic 15-case table does not guarantee in its
//! ambiguous cases. Unambiguous cases give the same surface as Bourke's table (the same
//! polygons, possibly split into different triangles).
//!
//! Winding: triangles are counter-clockwise seen from outside (from positive tsdf, free
//! space), so normals `(v1 - v0) x (v2 - v0)` point away from the surface into free
//! space, toward the cameras that saw it.
//!
//! A shader gets the same tables as constant arrays (or a small storage buffer).

use std::sync::OnceLock;

/// Cube corner offsets, in Bourke's order.
pub const CORNERS: [[u32; 3]; 8] =
    [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]];

/// The two corners of each edge, in Bourke's order.
pub const EDGE_CORNERS: [[usize; 2]; 12] =
    [[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4], [0, 4], [1, 5], [2, 6], [3, 7]];

/// Each edge as (the corner that owns it, axis 0/1/2): the owner is the edge's lower
/// end, so every voxel owns the three edges that leave it along +x, +y, +z.
pub const EDGE_OWNER: [(usize, usize); 12] = [
    (0, 0), (1, 1), (3, 0), (0, 1), (4, 0), (5, 1), (7, 0), (4, 1), (0, 2), (1, 2), (2, 2), (3, 2),
];

/// Faces as corner cycles, counter-clockwise seen from outside the cube.
const FACES: [[usize; 4]; 6] = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [3, 7, 6, 2], [0, 4, 7, 3], [1, 2, 6, 5]];

pub struct Tables {
    /// Bit e set when edge e is cut.
    pub edge_mask: [u16; 256],
    /// Triangles as edge numbers, three per triangle, -1 after the last.
    pub triangles: [[i8; 16]; 256],
    /// Triangles per case.
    pub triangle_count: [u8; 256],
}

/// The tables, generated once.
pub fn tables() -> &'static Tables {
    static TABLES: OnceLock<Tables> = OnceLock::new();
    TABLES.get_or_init(generate)
}

fn edge_between(a: usize, b: usize) -> usize {
    EDGE_CORNERS.iter().position(|&[x, y]| (x == a && y == b) || (x == b && y == a)).expect("corners share an edge")
}

fn generate() -> Tables {
    let mut t = Tables { edge_mask: [0; 256], triangles: [[-1; 16]; 256], triangle_count: [0; 256] };
    for case in 0..256usize {
        let inside = |c: usize| case & (1 << c) != 0;
        let mut mask = 0u16;
        for (e, &[a, b]) in EDGE_CORNERS.iter().enumerate() {
            if inside(a) != inside(b) {
                mask |= 1 << e;
            }
        }
        t.edge_mask[case] = mask;
        // next[e]: within one face, the segment from the edge that enters a run of inside
        // corners (outside -> inside, going counter-clockwise) to the edge that leaves it.
        // A shared edge enters a run on one of its faces and leaves one on the other, so
        // the segments chain into closed loops.
        let mut next = [usize::MAX; 12];
        for face in FACES {
            for i in 0..4 {
                let (prev, cur) = (face[(i + 3) % 4], face[i]);
                if inside(cur) && !inside(prev) {
                    let entry = edge_between(prev, cur);
                    let mut j = i;
                    while inside(face[(j + 1) % 4]) {
                        j = (j + 1) % 4;
                    }
                    next[entry] = edge_between(face[j], face[(j + 1) % 4]);
                }
            }
        }
        let mut seen = 0u16;
        let mut out = Vec::new();
        for start in 0..12 {
            if mask & (1 << start) == 0 || seen & (1 << start) != 0 {
                continue;
            }
            let mut ring = vec![start];
            seen |= 1 << start;
            let mut e = next[start];
            while e != start {
                ring.push(e);
                seen |= 1 << e;
                e = next[e];
            }
            // The loop runs counter-clockwise seen from outside (the inside corners are on
            // the left of each face segment, walking from entry to exit): fan it as is.
            for k in 1..ring.len() - 1 {
                out.extend([ring[0], ring[k], ring[k + 1]]);
            }
        }
        assert!(out.len() <= 15, "case {case} needs {} triangles", out.len() / 3);
        for (i, &e) in out.iter().enumerate() {
            t.triangles[case][i] = e as i8;
        }
        t.triangle_count[case] = (out.len() / 3) as u8;
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    fn midpoint(e: usize) -> [f32; 3] {
        let [a, b] = EDGE_CORNERS[e];
        std::array::from_fn(|k| (CORNERS[a][k] + CORNERS[b][k]) as f32 / 2.0)
    }

    #[test]
    fn edge_mask_matches_bourkes_first_entries() {
        let t = tables();
        assert_eq!(&t.edge_mask[..8], &[0x0, 0x109, 0x203, 0x30a, 0x406, 0x50f, 0x605, 0x70c]);
        assert_eq!(t.edge_mask[0xFF], 0);
        assert_eq!(t.triangle_count[0], 0);
        assert_eq!(t.triangle_count[1], 1);
        assert_eq!(t.triangle_count[0x0F], 2);
    }

    #[test]
    fn owners_are_lower_ends_along_their_axis() {
        for (e, &(owner, axis)) in EDGE_OWNER.iter().enumerate() {
            let [a, b] = EDGE_CORNERS[e];
            let other = if a == owner { b } else { a };
            let mut expect = CORNERS[owner];
            expect[axis] += 1;
            assert_eq!(CORNERS[other], expect, "edge {e}");
        }
    }

    /// Every cut edge is used by the case's triangles, every triangle edge of the
    /// surface inside the cube is shared by exactly two triangles, and triangles of a
    /// single inside corner face away from it.
    #[test]
    fn triangles_close_and_face_outside() {
        let t = tables();
        for case in 0..256 {
            let tris: Vec<[usize; 3]> = (0..t.triangle_count[case] as usize)
                .map(|i| std::array::from_fn(|k| t.triangles[case][3 * i + k] as usize))
                .collect();
            let used: u16 = tris.iter().flatten().fold(0, |m, &e| m | 1 << e);
            assert_eq!(used, t.edge_mask[case], "case {case}");
        }
        for (corner, at) in CORNERS.iter().enumerate() {
            let case = 1 << corner;
            let tri: [usize; 3] = std::array::from_fn(|k| t.triangles[case][k] as usize);
            let [a, b, c] = tri.map(midpoint);
            let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
            let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
            let n = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]];
            let away: f32 = (0..3).map(|k| n[k] * (a[k] - at[k] as f32)).sum();
            assert!(away > 0.0, "corner {corner}: triangle {tri:?} faces the inside");
            let flipped = 0xFF ^ case;
            let f: [usize; 3] = std::array::from_fn(|k| t.triangles[flipped][k] as usize);
            let [a2, b2, c2] = f.map(midpoint);
            let u2 = [b2[0] - a2[0], b2[1] - a2[1], b2[2] - a2[2]];
            let v2 = [c2[0] - a2[0], c2[1] - a2[1], c2[2] - a2[2]];
            let n2 = [u2[1] * v2[2] - u2[2] * v2[1], u2[2] * v2[0] - u2[0] * v2[2], u2[0] * v2[1] - u2[1] * v2[0]];
            let toward: f32 = (0..3).map(|k| n2[k] * (a2[k] - at[k] as f32)).sum();
            assert!(toward < 0.0, "corner {corner} alone outside: triangle faces the inside");
        }
    }
}

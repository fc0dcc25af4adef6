//! Our own build of the eight-wide tree ([`super::bvh8`]): obvhs's PLOC + reinsertion BVH2,
//! collapsed straight into `Node8`, in spatially coherent chunks. Why (issue 13, README
//! "Speed"): obvhs's BVH2 → CWBVH conversion needs the whole BVH2 (96 bytes per triangle) and a
//! cost table (112) at once, and its quantised boxes were decoded again afterwards; that was
//! 208 of the 269 bytes per triangle of peak memory at 1e7 triangles.
//!
//! - **Chunks.** Scenes of more than [`MIN_CHUNK_TRIS`] triangles are cut into at most
//!   [`CHUNKS`] compact runs (recursive median splits of the box centres along the longest axis,
//!   `median_partition`); each run gets its own PLOC + reinsertion, its BVH2 is collapsed below
//!   its top part (nodes of more than [`TOP_TRIS`] triangles) and freed with the PLOC scratch
//!   (~250 bytes per triangle of the chunk) before the next. The top parts are grafted below a
//!   PLOC tree over the chunks' root boxes, that small BVH2 gets obvhs's reinsertion (which
//!   moves subtrees across chunk borders) and is collapsed last, root at node 0, so the upper
//!   levels get the same collapse as an unchunked tree.
//! - **Collapse**: the SAH-optimal BVH2 → eight-wide conversion by dynamic programming (Ylitie,
//!   Karras & Laine, "Efficient Incoherent Ray Traversal on GPUs Through Compressed Wide BVHs",
//!   HPG 2017, §3; obvhs's CWBVH conversion does the same): per BVH2 node, bottom up, the least
//!   cost of its subtree given at most 1..7 slots of the parent (as one leaf of ≤ `max_leaf`
//!   (3) triangles, one inner node whose 8 slots its two children share, or spread over the
//!   children's slots), then top down each node takes the slots its table chose. The costs are
//!   [`COST`]'s (measured for our leaves, which pre-test 1–3 triangles at once). The tables
//!   (`Tables`, 22 bytes per chunk triangle) are made per chunk and freed with its BVH2, less
//!   than the PLOC scratch before them, so the peak does not move. A chunk's subtree below its
//!   top part becomes one slot (a leaf, or an inner node of its own) whose cost enters the
//!   final table over the grafted tree. Boxes are the BVH2's exact f32 boxes (no
//!   quantisation), padded by 2⁻²⁰ of the node's extent (`bvh8::Node8::set_slot` says why).
//!   Node children are allocated contiguously, depth first, as obvhs's conversion does. This
//!   replaced a greedy top-down collapse (open the largest child, absorb small subtrees, split
//!   leaves into spare slots): heavy scene 115 561 → 121 253 nodes, incoherent rays 1162 →
//!   1139 instructions and 6.0 → 5.6 last-level misses per ray (README "Speed").
//!
//! Deterministic: PLOC and reinsertion are obvhs's (their output does not depend on rayon's
//! scheduling, checked by `tests/render_driver.rs`'s thread-count test); the median splits
//! order by (centre, triangle number), a total order; the collapse is sequential (ties in the
//! tables go to the fewer slots and to the leaf).

use super::bvh8::{self, Node8};
use super::TriBox;
use crate::scene::Scene;
use glam::Vec3A;
use obvhs::bvh2::node::Bvh2Node;
use obvhs::bvh2::Bvh2;
use obvhs::BvhBuildParams;
use rayon::prelude::*;

/// Scenes up to this many triangles are built as one chunk.
pub(super) const MIN_CHUNK_TRIS: usize = 1 << 16;
/// Most chunks: the PLOC scratch of one chunk is then ≤ 1/16 of the scene's triangles times
/// ~250 bytes (≈ 16 bytes per scene triangle), below the final tree's own size.
pub(super) const CHUNKS: usize = 16;

/// The tree over `kept` (scene triangle numbers): `(nodes, tri_ids)`, node 0 the root and
/// `tri_ids[i]` the scene triangle at BVH-order position `i`. `kept` must not be empty; the
/// preset must not pre-split (`Slow` goes through obvhs's CWBVH, see `super::build_cwbvh`).
pub(super) fn build_bvh8(scene: &Scene, kept: Vec<u32>, params: &BvhBuildParams) -> (Vec<Node8>, Vec<u32>) {
    let (nodes, ids, _) = build_bvh8_costed(scene, kept, params);
    (nodes, ids)
}

/// [`build_bvh8`], also returning the tree's cost under [`COST`] as the cost tables computed it
/// (the tests check it against the emitted tree).
fn build_bvh8_costed(scene: &Scene, mut kept: Vec<u32>, params: &BvhBuildParams) -> (Vec<Node8>, Vec<u32>, f32) {
    debug_assert!(!kept.is_empty() && !params.pre_split);
    let max_leaf = params.max_prims_per_leaf.clamp(1, 3);
    let n = kept.len();
    let chunk_len = MIN_CHUNK_TRIS.max(n.div_ceil(CHUNKS));
    let chunks = n.div_ceil(chunk_len);
    let mut nodes: Vec<Node8> = Vec::new();
    if chunks == 1 {
        nodes.push(Node8::EMPTY);
        let bvh2 = chunk_bvh2(scene, &kept, params);
        let cost = collapse_chunk(bvh2, 0, 0, &mut nodes, &mut kept, max_leaf);
        return (nodes, kept, cost);
    }
    median_partition(scene, &mut kept, chunk_len);
    // Node 0 is kept for the root of the tree over the chunks.
    nodes.push(Node8::EMPTY);
    // The chunks' top parts, grafted below a tree over the chunks into one small BVH2 whose
    // leaves are finished subtrees (`words`): collapsing that whole BVH2 at the end gives the
    // upper levels the same collapse as an unchunked tree, where a chunk's root made
    // into a node of its own cost +15 % SAH (1e6 torus, 16 chunks).
    let mut tops: Vec<Vec<Bvh2Node>> = Vec::with_capacity(chunks);
    let mut words: Vec<u32> = Vec::new();
    let mut word_costs: Vec<f32> = Vec::new();
    let mut boxes = Vec::with_capacity(chunks);
    for c in 0..chunks {
        let range = c * chunk_len..((c + 1) * chunk_len).min(n);
        let bvh2 = chunk_bvh2(scene, &kept[range.clone()], params);
        let b = bvh2.nodes[0].aabb();
        boxes.push(TriBox { lo: b.min.into(), hi: b.max.into() });
        tops.push(collapse_chunk_below_top(bvh2, range.start, &mut nodes, &mut kept[range], max_leaf, &mut words, &mut word_costs));
        // The chunk's PLOC scratch is free now: hand it back before the next chunk's.
        release_freed_memory();
    }
    let top = obvhs::ploc::PlocBuilder::with_capacity(boxes.len()).build(
        params.ploc_search_distance,
        &boxes,
        (0..boxes.len() as u32).collect(),
        params.sort_precision,
        params.search_depth_threshold,
    );
    let mut graft = graft(&top, tops, words.len());
    // Reinsertion over the grafted BVH2 (all its nodes as candidates: it has ~2n/256 of them)
    // moves chunk subtrees across the chunk borders: heavy scene SAH 13.41 → 11.63 (one chunk:
    // 11.54).
    obvhs::bvh2::reinsertion::ReinsertionOptimizer::default().run(&mut graft, 1.0, None);
    let tables = cost_tables(&mut graft, &LeafCost::Subtrees { costs: &word_costs });
    collapse_from(&graft, &tables, 0, 0, &mut nodes, &mut Terminal::Subtrees { words: &words });
    nodes.shrink_to_fit();
    (nodes, kept, tables.cost1[0])
}

/// Chunk subtrees of more triangles than this stay BVH2 nodes until the final collapse over all
/// chunks (see [`build_bvh8`]); smaller ones are collapsed at once. 2 · n / 256 BVH2 nodes
/// (0.4 bytes per triangle) are kept, and the subtrees below are small beside a chunk.
const TOP_TRIS: u32 = 256;

/// Collapse a chunk's BVH2 below its top part (the nodes of more than [`TOP_TRIS`] triangles):
/// each maximal smaller subtree becomes one slot, a leaf (≤ `max_leaf` triangles) or a finished
/// subtree of nodes, as its cost table decides; its `child` word is appended to `words` and its
/// cost to `word_costs`. Returns the top part as BVH2 nodes (root first, children adjacent) whose
/// leaves have `prim_count` 1 and `first_index` = their word's index. Reorders `ids` into BVH
/// order as [`collapse_chunk`] does. The cost tables live as long as the chunk's BVH2.
#[allow(clippy::too_many_arguments)] // the chunk's inputs and the three growing outputs
fn collapse_chunk_below_top(
    mut bvh2: Bvh2,
    first_base: usize,
    nodes: &mut Vec<Node8>,
    ids: &mut [u32],
    max_leaf: u32,
    words: &mut Vec<u32>,
    word_costs: &mut Vec<f32>,
) -> Vec<Bvh2Node> {
    let tables = cost_tables(&mut bvh2, &LeafCost::Triangles { max_leaf });
    let mut order = Vec::with_capacity(ids.len());
    let mut top: Vec<Bvh2Node> = vec![bvh2.nodes[0]];
    // (index in `top`, BVH2 node)
    let mut work = vec![(0usize, 0u32)];
    while let Some((t, b)) = work.pop() {
        let nd = bvh2.nodes[b as usize];
        if nd.prim_count == 0 && nd.meta1 > TOP_TRIS {
            let first = top.len();
            top.push(bvh2.nodes[nd.first_index as usize]);
            top.push(bvh2.nodes[nd.first_index as usize + 1]);
            top[t].first_index = first as u32;
            work.push((first + 1, nd.first_index + 1));
            work.push((first, nd.first_index));
            continue;
        }
        let word = if tables.dec[b as usize][0] & D_LEAF != 0 {
            let start = first_base as u32 + order.len() as u32;
            gather(&bvh2, b, &mut order);
            bvh8::leaf_word(start, first_base as u32 + order.len() as u32 - start)
        } else {
            let root = nodes.len() as u32;
            nodes.push(Node8::EMPTY);
            collapse_from(&bvh2, &tables, b, root, nodes, &mut Terminal::Triangles { order: &mut order, first_base: first_base as u32 });
            root
        };
        top[t].prim_count = 1;
        top[t].first_index = words.len() as u32;
        words.push(word);
        word_costs.push(tables.cost1[b as usize]);
    }
    drop(tables);
    drop(bvh2);
    debug_assert_eq!(order.len(), ids.len());
    let local: Vec<u32> = order.iter().map(|&p| ids[p as usize]).collect();
    ids.copy_from_slice(&local);
    top
}

/// One BVH2: the tree over the chunks (`top`, PLOC leaves = chunk numbers) with each leaf
/// replaced by that chunk's top part. Its leaves index `words` directly (identity primitive map
/// of `word_count` entries).
fn graft(top: &Bvh2, tops: Vec<Vec<Bvh2Node>>, word_count: usize) -> Bvh2 {
    let mut offsets = Vec::with_capacity(tops.len());
    let mut at = top.nodes.len();
    for t in &tops {
        offsets.push(at);
        at += t.len() - 1; // the chunk's root replaces the top tree's leaf
    }
    let mut out: Vec<Bvh2Node> = Vec::with_capacity(at);
    out.extend_from_slice(&top.nodes);
    // Chunk c's node k (k ≥ 1) goes to offsets[c] + k − 1; its root to the top tree's leaf.
    let place = |c: usize, k: usize| offsets[c] + k - 1;
    for (c, t) in tops.iter().enumerate() {
        for (k, nd) in t.iter().enumerate().skip(1) {
            let mut nd = *nd;
            if nd.prim_count == 0 {
                nd.first_index = place(c, nd.first_index as usize) as u32;
            }
            debug_assert_eq!(out.len(), place(c, k));
            out.push(nd);
        }
    }
    for (leaf, nd) in top.nodes.iter().enumerate() {
        if nd.prim_count == 0 {
            continue;
        }
        let c = top.primitive_indices[nd.first_index as usize] as usize;
        let mut root = tops[c][0];
        if root.prim_count == 0 {
            root.first_index = place(c, root.first_index as usize) as u32;
        }
        out[leaf] = root;
    }
    Bvh2 { nodes: out, primitive_indices: (0..word_count as u32).collect(), ..Default::default() }
}

/// obvhs's BVH2 (PLOC + reinsertion, the preset's parameters) over the scene triangles `ids`;
/// its primitive ids index `ids`. Also the BVH2 of `super::build_cwbvh` (the comparison build).
pub(super) fn chunk_bvh2(scene: &Scene, ids: &[u32], params: &BvhBuildParams) -> Bvh2 {
    let boxes: Vec<TriBox> = ids.par_iter().map(|&i| tri_box(scene, i)).collect();
    let mut bvh2 = obvhs::ploc::PlocBuilder::with_capacity(boxes.len()).build(
        params.ploc_search_distance,
        &boxes,
        (0..boxes.len() as u32).collect(),
        params.sort_precision,
        params.search_depth_threshold,
    );
    drop(boxes);
    bvh2.uses_spatial_splits = false;
    obvhs::bvh2::reinsertion::ReinsertionOptimizer::default().run(&mut bvh2, params.reinsertion_batch_ratio, None);
    bvh2
}

/// A triangle's box exactly as obvhs's `Triangle::aabb` computes it.
pub(super) fn tri_box(scene: &Scene, i: u32) -> TriBox {
    let c = scene.triangles[i as usize].v.map(|v| Vec3A::from(scene.positions[v as usize]));
    let b = obvhs::aabb::Aabb::from_points(&c);
    TriBox { lo: b.min.into(), hi: b.max.into() }
}

/// Collapse a chunk's BVH2 into nodes (its root into `nodes[root]`, already allocated) and
/// reorder `ids` (the chunk's scene triangle numbers, indexed by the BVH2's primitive ids) into
/// BVH order; leaves index BVH order from `first_base` (the chunk's offset in the whole list).
/// Returns the cost of the collapsed tree (the root's table entry).
fn collapse_chunk(mut bvh2: Bvh2, root: u32, first_base: usize, nodes: &mut Vec<Node8>, ids: &mut [u32], max_leaf: u32) -> f32 {
    let tables = cost_tables(&mut bvh2, &LeafCost::Triangles { max_leaf });
    let cost = tables.cost1[0];
    let mut order = Vec::with_capacity(ids.len());
    collapse_from(&bvh2, &tables, 0, root, nodes, &mut Terminal::Triangles { order: &mut order, first_base: first_base as u32 });
    drop(tables);
    drop(bvh2);
    debug_assert_eq!(order.len(), ids.len());
    let local: Vec<u32> = order.iter().map(|&p| ids[p as usize]).collect();
    ids.copy_from_slice(&local);
    cost
}

/// The surface-area cost model the collapse minimises, per unit of (half) surface area of the
/// box tested (the probability that a ray through the parent enters it): an eight-wide node
/// test costs `node`, a leaf of `n` triangles `leaf + n · tri`.
#[derive(Clone, Copy, Debug)]
pub(super) struct CostModel {
    pub node: f32,
    pub leaf: f32,
    pub tri: f32,
}

/// The collapse's cost model: node 1, leaf 1 + 0.1 per triangle. A leaf's triangles are
/// pre-tested together in one four-lane test (`super::leaf`) and only candidates get the scalar
/// test, so a leaf costs about as much as a node test whatever its 1–3 triangles. Chosen by
/// instructions per ray (callgrind, heavy scene, 20 000 rays per set, incoherent / shadow): this
/// model 1139 / 856; node 1, triangle 1 (the `sah_cost` figure's model, SAH 11.09) 1176 / 884;
/// node 1, triangle 0.3 (obvhs's conversion) 1153 / 866; node 1, leaf 0.3, triangle 0.1 1141 /
/// 857; leaf 2 / triangle 0.1, leaf 1 / triangle 0 and leaf 0.6 / triangle 0.05 1139–1140.
pub(super) const COST: CostModel = CostModel { node: 1.0, leaf: 1.0, tri: 0.1 };

/// Decision bytes of [`Tables::dec`]: the subtree is one leaf slot; one inner-node slot (low 3
/// bits: the slots its left child gets of the node's 8, minus one); or it is spread over its
/// children's slots (low 3 bits: the left child's share, minus one).
const D_LEAF: u8 = 0x80;
const D_NODE: u8 = 0x40;
const D_SPREAD: u8 = 0x20;

/// The dynamic program of Ylitie, Karras & Laine (HPG 2017, §3) for the SAH-optimal BVH2 →
/// eight-wide conversion: per BVH2 node, how to represent its subtree with at most `i` slots of
/// the parent (`dec[node][i − 1]`, i = 1..7, see [`D_LEAF`]) and its least cost as one slot
/// (`cost1`). The costs with 2..7 slots live only until the parent's row is made
/// (`cost_tables`), so this is 11 bytes per BVH2 node, 22 per triangle of the chunk (the full
/// rows would be 70), freed with the chunk's BVH2.
struct Tables {
    cost1: Vec<f32>,
    dec: Vec<[u8; 7]>,
}

/// What a BVH2 leaf, or a small subtree, costs as one leaf slot.
enum LeafCost<'a> {
    /// Triangles: a subtree of ≤ `max_leaf` triangles may become a leaf.
    Triangles { max_leaf: u32 },
    /// The grafted tree over the chunks: its leaves are finished subtrees, primitive `p` of cost
    /// `costs[p]`; no inner node may become a leaf.
    Subtrees { costs: &'a [f32] },
}

/// The cost tables of `bvh2`, bottom up (post-order, no recursion: reinsertion can make trees
/// deep). With [`LeafCost::Triangles`] also writes each node's triangle count into its unused
/// `meta1` field (the chunk's top part is cut by it).
fn cost_tables(bvh2: &mut Bvh2, leaf: &LeafCost) -> Tables {
    let m = COST;
    let len = bvh2.nodes.len();
    let mut t = Tables { cost1: vec![0.0; len], dec: vec![[0; 7]; len] };
    let nodes = &mut bvh2.nodes;
    let mut stack = Vec::with_capacity(256);
    stack.push((0u32, false));
    // The full cost rows of the finished subtrees whose parent is not done yet (post-order: the
    // right child finishes first, so a parent finds its left child's row on top).
    let mut rows: Vec<[f32; 7]> = Vec::with_capacity(256);
    while let Some((i, done)) = stack.pop() {
        let nd = nodes[i as usize];
        let area = nd.aabb().half_area();
        if nd.prim_count > 0 {
            nodes[i as usize].meta1 = nd.prim_count;
            let c = match leaf {
                LeafCost::Triangles { .. } => area * (m.leaf + m.tri * nd.prim_count as f32),
                LeafCost::Subtrees { costs } => costs[bvh2.primitive_indices[nd.first_index as usize] as usize],
            };
            t.cost1[i as usize] = c;
            t.dec[i as usize] = [D_LEAF; 7];
            rows.push([c; 7]);
        } else if done {
            let (l, r) = (nd.first_index as usize, nd.first_index as usize + 1);
            let count = nodes[l].meta1.saturating_add(nodes[r].meta1);
            nodes[i as usize].meta1 = count;
            let (Some(cl), Some(cr)) = (rows.pop(), rows.pop()) else { unreachable!("both children finished first") };
            // One slot: an inner node whose eight slots the children share, or a leaf.
            let mut spread = f32::INFINITY;
            let mut split = 0u8;
            for j in 0..7 {
                let c = cl[j] + cr[6 - j];
                if c < spread {
                    spread = c;
                    split = j as u8;
                }
            }
            let inner = area * m.node + spread;
            let as_leaf = match leaf {
                LeafCost::Triangles { max_leaf } if count <= *max_leaf => area * (m.leaf + m.tri * count as f32),
                _ => f32::INFINITY,
            };
            let (mut c, mut d) = if as_leaf <= inner { (as_leaf, D_LEAF) } else { (inner, D_NODE | split) };
            t.cost1[i as usize] = c;
            t.dec[i as usize][0] = d;
            let mut row = [c; 7];
            // Up to `s` slots: as with fewer, or spread over the children (each gets ≥ 1).
            for s in 2..8usize {
                for j in 1..s {
                    let v = cl[j - 1] + cr[s - j - 1];
                    if v < c {
                        c = v;
                        d = D_SPREAD | (j - 1) as u8;
                    }
                }
                row[s - 1] = c;
                t.dec[i as usize][s - 1] = d;
            }
            rows.push(row);
        } else {
            stack.push((i, true));
            stack.push((nd.first_index, false));
            stack.push((nd.first_index + 1, false));
        }
    }
    t
}

/// The slots of BVH2 node `n` given at most `s` slots (its decision `dec[n][s − 1]`), appended
/// to `out` left to right. Recursion depth ≤ 7 (every level spends a slot).
fn slots_of(bvh2: &Bvh2, t: &Tables, n: u32, s: usize, out: &mut [u32; 8], len: &mut usize) {
    let d = t.dec[n as usize][s - 1];
    if d & D_SPREAD != 0 {
        let j = (d & 7) as usize + 1;
        let l = bvh2.nodes[n as usize].first_index;
        slots_of(bvh2, t, l, j, out, len);
        slots_of(bvh2, t, l + 1, s - j, out, len);
    } else {
        out[*len] = n;
        *len += 1;
    }
}

/// What a slot decided as a leaf becomes.
enum Terminal<'a> {
    /// A subtree of ≤ `max_leaf` triangles becomes a leaf; its primitive ids are appended to
    /// `order` and the leaf indexes BVH order from `first_base`.
    Triangles { order: &'a mut Vec<u32>, first_base: u32 },
    /// A BVH2 leaf is a finished subtree or leaf: primitive `p` has the `child` word `words[p]`.
    Subtrees { words: &'a [u32] },
}

/// Collapse of the subtree under BVH2 node `start` (root into the allocated `nodes[root]`) as
/// the cost tables decide; see the module docs.
fn collapse_from(bvh2: &Bvh2, t: &Tables, start: u32, root: u32, nodes: &mut Vec<Node8>, term: &mut Terminal) {
    let bn = &bvh2.nodes;
    let mut work = vec![(root, start)];
    while let Some((at, b)) = work.pop() {
        let mut slots = [0u32; 8];
        let mut len = 0;
        let d = t.dec[b as usize][0];
        if d & D_LEAF != 0 {
            // Only a root can be a leaf here (a tree of ≤ 3 triangles): one slot.
            slots[0] = b;
            len = 1;
        } else {
            let j = (d & 7) as usize + 1;
            let l = bn[b as usize].first_index;
            slots_of(bvh2, t, l, j, &mut slots, &mut len);
            slots_of(bvh2, t, l + 1, 8 - j, &mut slots, &mut len);
        }
        let mut node = Node8::EMPTY;
        let bb = bn[b as usize].aabb();
        let pad = (bb.max - bb.min).to_array().map(|e| e * (1.0 / 1048576.0));
        // The slots that are inner nodes, (node index, BVH2 node): at most 8, no heap.
        let mut inner = [(0u32, 0u32); 8];
        let mut inner_len = 0;
        for (s, &i) in slots[..len].iter().enumerate() {
            let nd = &bn[i as usize];
            let child = if t.dec[i as usize][0] & D_LEAF != 0 {
                match term {
                    Terminal::Triangles { order, first_base } => {
                        let start = *first_base + order.len() as u32;
                        gather(bvh2, i, order);
                        bvh8::leaf_word(start, *first_base + order.len() as u32 - start)
                    }
                    Terminal::Subtrees { words } => {
                        debug_assert_eq!(nd.prim_count, 1, "grafted leaves hold one word");
                        words[bvh2.primitive_indices[nd.first_index as usize] as usize]
                    }
                }
            } else {
                let idx = nodes.len() as u32;
                nodes.push(Node8::EMPTY);
                inner[inner_len] = (idx, i);
                inner_len += 1;
                idx
            };
            node.set_slot(s, child, nd.aabb().min.into(), nd.aabb().max.into(), pad);
        }
        nodes[at as usize] = node;
        // Depth first, first child first.
        work.extend(inner[..inner_len].iter().rev().copied());
    }
}

/// Append the primitive ids under BVH2 node `i` (left to right) to `order`.
///
/// Called once per leaf (673 k times for the heavy scene), on subtrees of ≤ `max_leaf` (3)
/// triangles, so the stack lives in a fixed array: a heap-allocated stack per call was 313 M of
/// the build's instructions (callgrind), mostly malloc and free. A deeper subtree spills the
/// array's contents to `deeper` (the stack's bottom part), so the order stays last in, first out.
fn gather(bvh2: &Bvh2, i: u32, order: &mut Vec<u32>) {
    const FIXED: usize = 16;
    let mut stack = [0u32; FIXED];
    stack[0] = i;
    let mut len = 1;
    let mut deeper: Vec<u32> = Vec::new();
    loop {
        let j = if len > 0 {
            len -= 1;
            stack[len]
        } else {
            match deeper.pop() {
                Some(j) => j,
                None => break,
            }
        };
        let nd = &bvh2.nodes[j as usize];
        if nd.prim_count > 0 {
            let f = nd.first_index as usize;
            order.extend_from_slice(&bvh2.primitive_indices[f..f + nd.prim_count as usize]);
        } else {
            if len + 2 > FIXED {
                deeper.extend_from_slice(&stack[..len]);
                len = 0;
            }
            stack[len] = nd.first_index + 1;
            stack[len + 1] = nd.first_index;
            len += 2;
        }
    }
}

/// Hand the heap memory freed by a chunk build back to the system before the next chunk's
/// scratch (and, after the last, the triangle data: 48 bytes per triangle) is allocated: glibc
/// keeps freed blocks below its dynamic mmap threshold (up to 32 MB; each freed mapped block
/// raises it) resident in its arenas, the rayon workers' ones included, so a chunk's PLOC
/// scratch stayed in the process's peak (≈ 15 bytes per triangle at 1e7, README "Speed").
/// `malloc_trim(0)` returns the free pages of every arena and leaves the allocator's settings
/// alone (session 7 fixed the mmap threshold at 1 MiB for the whole process instead: the same
/// peak, but every later block of 1 MiB or more was then mapped and unmapped, page faults and
/// TLB shootdowns in the sweeps and the fusion). Other allocators: no-op.
pub(super) fn release_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        extern "C" {
            fn malloc_trim(pad: usize) -> std::ffi::c_int;
        }
        // SAFETY: glibc's malloc_trim takes no pointers and may be called at any time.
        unsafe {
            malloc_trim(0);
        }
    }
}


/// Reorder `kept` so that every run of `chunk_len` triangles (the chunks) is a compact region:
/// recursive median splits of the box centres along the longest axis of their bounds (a k-d
/// partition; ties by triangle number, so the order is deterministic), down to runs of at most
/// `chunk_len`, each split at a multiple of `chunk_len`.
fn median_partition(scene: &Scene, kept: &mut Vec<u32>, chunk_len: usize) {
    let mut items: Vec<([f32; 3], u32)> = kept
        .par_iter()
        .map(|&i| {
            let b = tri_box(scene, i);
            ([0, 1, 2].map(|k| 0.5 * b.lo[k] + 0.5 * b.hi[k]), i)
        })
        .collect();
    *kept = Vec::new();
    let mut work = vec![(0usize, items.len())];
    while let Some((a, b)) = work.pop() {
        if b - a <= chunk_len {
            continue;
        }
        let r = &mut items[a..b];
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for (c, _) in r.iter() {
            for k in 0..3 {
                lo[k] = lo[k].min(c[k]);
                hi[k] = hi[k].max(c[k]);
            }
        }
        let axis = (0..3).max_by(|&x, &y| (hi[x] - lo[x]).total_cmp(&(hi[y] - lo[y]))).unwrap_or(0);
        // Split at the multiple of chunk_len nearest the middle, so that only the last chunk is short.
        let chunks = (b - a).div_ceil(chunk_len);
        let mid = (chunks / 2) * chunk_len;
        r.select_nth_unstable_by(mid, |x, y| x.0[axis].total_cmp(&y.0[axis]).then(x.1.cmp(&y.1)));
        work.push((a + mid, b));
        work.push((a, a + mid));
    }
    *kept = items.iter().map(|x| x.1).collect();
}


#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Material, Triangle};
    use glam::Vec3;

    /// `n` small random triangles in the unit cube (a xorshift generator: deterministic).
    fn soup(n: usize, seed: u64) -> Scene {
        let mut s = seed;
        let mut next = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 40) as f32 / (1u64 << 24) as f32
        };
        let mut positions = Vec::with_capacity(3 * n);
        for _ in 0..n {
            let c = Vec3::new(next(), next(), next());
            for _ in 0..3 {
                positions.push(c + 0.05 * Vec3::new(next(), next(), next()));
            }
        }
        Scene {
            positions,
            triangles: (0..n as u32).map(|i| Triangle { v: [3 * i, 3 * i + 1, 3 * i + 2], material: 0 }).collect(),
            materials: vec![Material::default()],
            ..Default::default()
        }
    }

    /// The emitted tree costs what the tables say (the extraction follows the decisions), one
    /// chunk and several, and every triangle is in exactly one leaf.
    #[test]
    fn emitted_tree_costs_what_the_tables_say() {
        for (n, seed) in [(40usize, 1u64), (3000, 2), (150_000, 3)] {
            let scene = soup(n, seed);
            let (nodes, ids, cost) = build_bvh8_costed(&scene, (0..n as u32).collect(), &BvhBuildParams::medium_build());
            let m = COST;
            let (emitted, _) = bvh8::model_cost(&nodes, m.node as f64, m.leaf as f64, m.tri as f64);
            // The stored boxes are padded by 2⁻²⁰ of their node's extent; f32 sums in the tables.
            let rel = (emitted - cost as f64).abs() / emitted;
            assert!(rel < 1e-4, "{n} triangles: emitted tree {emitted}, tables {cost}");
            let mut seen = vec![false; n];
            for (first, count) in bvh8::leaves(&nodes) {
                for &t in &ids[first..first + count] {
                    assert!(!std::mem::replace(&mut seen[t as usize], true), "triangle {t} twice");
                }
            }
            assert!(seen.iter().all(|&s| s), "{n} triangles: some in no leaf");
        }
    }

    /// The tables' cost is the optimum over every eight-wide tree the BVH2 can be collapsed to,
    /// found by enumerating every cut of ≤ 8 subtrees below every node (tiny trees only).
    #[test]
    fn tables_are_optimal_against_enumeration() {
        for seed in 1..6u64 {
            let n = 9 + seed as usize;
            let scene = soup(n, seed);
            let ids: Vec<u32> = (0..n as u32).collect();
            let mut bvh2 = chunk_bvh2(&scene, &ids, &BvhBuildParams::medium_build());
            let t = cost_tables(&mut bvh2, &LeafCost::Triangles { max_leaf: 3 });
            let m = COST;
            let bn = &bvh2.nodes;
            // All cuts of ≤ 8 subtrees of node i (lists of BVH2 nodes).
            fn cuts(bn: &[Bvh2Node], i: u32) -> Vec<Vec<u32>> {
                let mut out = vec![vec![i]];
                let nd = bn[i as usize];
                if nd.prim_count == 0 {
                    for a in cuts(bn, nd.first_index) {
                        for b in cuts(bn, nd.first_index + 1) {
                            if a.len() + b.len() <= 8 {
                                out.push([a.clone(), b].concat());
                            }
                        }
                    }
                }
                out
            }
            fn best(bn: &[Bvh2Node], i: u32, m: CostModel, memo: &mut Vec<Option<f64>>) -> f64 {
                if let Some(c) = memo[i as usize] {
                    return c;
                }
                let nd = bn[i as usize];
                let area = nd.aabb().half_area() as f64;
                let leaf = if nd.meta1 <= 3 { area * (m.leaf as f64 + m.tri as f64 * nd.meta1 as f64) } else { f64::INFINITY };
                if nd.prim_count > 0 {
                    memo[i as usize] = Some(leaf);
                    return leaf;
                }
                let mut inner = f64::INFINITY;
                for a in cuts(bn, nd.first_index) {
                    for b in cuts(bn, nd.first_index + 1) {
                        if a.len() + b.len() <= 8 {
                            let c: f64 = a.iter().chain(&b).map(|&k| best(bn, k, m, memo)).sum();
                            inner = inner.min(c);
                        }
                    }
                }
                let c = leaf.min(area * m.node as f64 + inner);
                memo[i as usize] = Some(c);
                c
            }
            let want = best(bn, 0, m, &mut vec![None; bn.len()]);
            let got = t.cost1[0] as f64;
            assert!((got - want).abs() <= 1e-5 * want, "seed {seed}: tables {got}, enumeration {want}");
        }
    }
}

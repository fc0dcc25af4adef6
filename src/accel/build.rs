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
//! - **Collapse** (greedy top-down, in the spirit of Embree's BVH2 → wide collapse: open the
//!   child of largest surface area), tuned for few, full nodes: a leaf is a subtree of
//!   ≤ `max_leaf` (3) triangles, and a subtree's *canonical cut* is its maximal such subtrees.
//!   A node's slots start as the BVH2 node's two children; (1) the largest slot whose canonical
//!   cut has more than 8 leaves is replaced by its two children until 8 slots are used; (2)
//!   whole small subtrees are absorbed (replaced by their canonical cut) while they fit,
//!   largest first, each saving a node; (3) spare slots split leaves, largest first (a box test
//!   costs nothing extra in the eight-wide node test, a triangle test does). Any slot still of
//!   more than 3 triangles becomes an inner node (one whose cut fits 8 slots is a bottom node).
//!   Boxes are the BVH2's exact f32 boxes (no quantisation), padded by 2⁻²⁰ of the node's extent
//!   (`bvh8::Node8::set_slot` says why). Node children are allocated contiguously, depth
//!   first, as obvhs's conversion does.
//!
//! Deterministic: PLOC and reinsertion are obvhs's (their output does not depend on rayon's
//! scheduling, checked by `tests/render_driver.rs`'s thread-count test); the median splits
//! order by (centre, triangle number), a total order; the collapse is sequential.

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
pub(super) fn build_bvh8(scene: &Scene, mut kept: Vec<u32>, params: &BvhBuildParams) -> (Vec<Node8>, Vec<u32>) {
    debug_assert!(!kept.is_empty() && !params.pre_split);
    let max_leaf = params.max_prims_per_leaf.clamp(1, 3);
    let n = kept.len();
    let chunk_len = MIN_CHUNK_TRIS.max(n.div_ceil(CHUNKS));
    let chunks = n.div_ceil(chunk_len);
    let mut nodes: Vec<Node8> = Vec::new();
    if chunks == 1 {
        nodes.push(Node8::EMPTY);
        let bvh2 = chunk_bvh2(scene, &kept, params);
        collapse_chunk(bvh2, 0, 0, &mut nodes, &mut kept, max_leaf);
        return (nodes, kept);
    }
    median_partition(scene, &mut kept, chunk_len);
    // Node 0 is kept for the root of the tree over the chunks.
    nodes.push(Node8::EMPTY);
    // The chunks' top parts, grafted below a tree over the chunks into one small BVH2 whose
    // leaves are finished subtrees (`words`): collapsing that whole BVH2 at the end gives the
    // upper levels the same greedy collapse as an unchunked tree, where a chunk's root made
    // into a node of its own cost +15 % SAH (1e6 torus, 16 chunks).
    let mut tops: Vec<Vec<Bvh2Node>> = Vec::with_capacity(chunks);
    let mut words: Vec<u32> = Vec::new();
    let mut boxes = Vec::with_capacity(chunks);
    for c in 0..chunks {
        let range = c * chunk_len..((c + 1) * chunk_len).min(n);
        let bvh2 = chunk_bvh2(scene, &kept[range.clone()], params);
        let b = bvh2.nodes[0].aabb();
        boxes.push(TriBox { lo: b.min.into(), hi: b.max.into() });
        tops.push(collapse_chunk_below_top(bvh2, range.start, &mut nodes, &mut kept[range], max_leaf, &mut words));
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
    collapse(&graft, 0, &mut nodes, &mut Terminal::Subtrees { words: &words });
    nodes.shrink_to_fit();
    (nodes, kept)
}

/// Chunk subtrees of more triangles than this stay BVH2 nodes until the final collapse over all
/// chunks (see [`build_bvh8`]); smaller ones are collapsed at once. 2 · n / 256 BVH2 nodes
/// (0.4 bytes per triangle) are kept, and the subtrees below are small beside a chunk.
const TOP_TRIS: u32 = 256;

/// Collapse a chunk's BVH2 below its top part (the nodes of more than [`TOP_TRIS`] triangles):
/// each maximal smaller subtree becomes a leaf (≤ `max_leaf` triangles) or a finished subtree of
/// nodes, its `child` word appended to `words`. Returns the top part as BVH2 nodes (root first,
/// children adjacent) whose leaves have `prim_count` 1 and `first_index` = their word's index.
/// Reorders `ids` into BVH order as [`collapse_chunk`] does.
fn collapse_chunk_below_top(mut bvh2: Bvh2, first_base: usize, nodes: &mut Vec<Node8>, ids: &mut [u32], max_leaf: u32, words: &mut Vec<u32>) -> Vec<Bvh2Node> {
    subtree_counts(&mut bvh2, max_leaf);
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
        let word = if nd.prim_count > 0 || nd.meta1 <= max_leaf {
            let start = first_base as u32 + order.len() as u32;
            gather(&bvh2, b, &mut order);
            bvh8::leaf_word(start, first_base as u32 + order.len() as u32 - start)
        } else {
            let root = nodes.len() as u32;
            nodes.push(Node8::EMPTY);
            collapse_from(&bvh2, b, root, nodes, &mut Terminal::Triangles { order: &mut order, first_base: first_base as u32, max_leaf });
            root
        };
        top[t].prim_count = 1;
        top[t].first_index = words.len() as u32;
        words.push(word);
    }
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
fn collapse_chunk(mut bvh2: Bvh2, root: u32, first_base: usize, nodes: &mut Vec<Node8>, ids: &mut [u32], max_leaf: u32) {
    subtree_counts(&mut bvh2, max_leaf);
    let mut order = Vec::with_capacity(ids.len());
    collapse(&bvh2, root, nodes, &mut Terminal::Triangles { order: &mut order, first_base: first_base as u32, max_leaf });
    drop(bvh2);
    debug_assert_eq!(order.len(), ids.len());
    let local: Vec<u32> = order.iter().map(|&p| ids[p as usize]).collect();
    ids.copy_from_slice(&local);
}

/// Per BVH2 node, into its unused `meta1` / `meta2` fields: the triangles under it, and how
/// many leaves its canonical cut has (the maximal subtrees of ≤ `max_leaf` triangles; 1 for a
/// node that is itself such a subtree). Post-order, no recursion: reinsertion can make trees deep.
fn subtree_counts(bvh2: &mut Bvh2, max_leaf: u32) {
    let nodes = &mut bvh2.nodes;
    let mut stack = vec![(0u32, false)];
    while let Some((i, done)) = stack.pop() {
        let nd = nodes[i as usize];
        if nd.prim_count > 0 {
            nodes[i as usize].meta1 = nd.prim_count;
            nodes[i as usize].meta2 = 1;
        } else if done {
            let (l, r) = (nodes[nd.first_index as usize], nodes[nd.first_index as usize + 1]);
            let count = l.meta1.saturating_add(r.meta1);
            nodes[i as usize].meta1 = count;
            nodes[i as usize].meta2 = if count <= max_leaf { 1 } else { l.meta2.saturating_add(r.meta2) };
        } else {
            stack.push((i, true));
            stack.push((nd.first_index, false));
            stack.push((nd.first_index + 1, false));
        }
    }
}

/// What a BVH2 subtree that is not opened further becomes.
enum Terminal<'a> {
    /// A subtree of ≤ `max_leaf` triangles (count in `meta1`) becomes a leaf; its primitive ids
    /// are appended to `order` and the leaf indexes BVH order from `first_base`.
    Triangles { order: &'a mut Vec<u32>, first_base: u32, max_leaf: u32 },
    /// A BVH2 leaf is a finished subtree or leaf: primitive `p` has the `child` word `words[p]`.
    Subtrees { words: &'a [u32] },
}

impl Terminal<'_> {
    /// Whether the slot must not stay an inner node (it becomes a leaf or a chunk).
    fn is_terminal(&self, b: &Bvh2Node) -> bool {
        match self {
            Terminal::Triangles { max_leaf, .. } => b.prim_count > 0 || b.meta1 <= *max_leaf,
            Terminal::Subtrees { .. } => b.prim_count > 0,
        }
    }
}

/// Greedy top-down collapse of `bvh2` (root into the allocated `nodes[root]`); see the module docs.
fn collapse(bvh2: &Bvh2, root: u32, nodes: &mut Vec<Node8>, term: &mut Terminal) {
    collapse_from(bvh2, 0, root, nodes, term);
}

/// [`collapse`] of the subtree under BVH2 node `start`.
fn collapse_from(bvh2: &Bvh2, start: u32, root: u32, nodes: &mut Vec<Node8>, term: &mut Terminal) {
    let bn = &bvh2.nodes;
    let area = |i: u32| bn[i as usize].aabb().half_area();
    let mut work = vec![(root, start)];
    while let Some((at, b)) = work.pop() {
        let mut slots = [0u32; 8];
        let mut len;
        if term.is_terminal(&bn[b as usize]) {
            slots[0] = b;
            len = 1;
        } else {
            slots[0] = bn[b as usize].first_index;
            slots[1] = slots[0] + 1;
            len = 2;
            // The largest slot (by area) among those that pass `ok`.
            let largest = |slots: &[u32], ok: &dyn Fn(&Bvh2Node) -> bool| {
                let mut best: Option<(usize, f32)> = None;
                for (s, &i) in slots.iter().enumerate() {
                    if ok(&bn[i as usize]) && best.is_none_or(|(_, a)| area(i) > a) {
                        best = Some((s, area(i)));
                    }
                }
                best.map(|(s, _)| s)
            };
            // 1. Open the largest slot whose subtree cannot fit one node (its canonical cut has
            //    more than 8 leaves; in the top tree: any inner node).
            let tri_leaf = match term {
                Terminal::Triangles { max_leaf, .. } => Some(*max_leaf),
                Terminal::Subtrees { .. } => None,
            };
            let big = |nd: &Bvh2Node| {
                nd.prim_count == 0
                    && match tri_leaf {
                        Some(_) => nd.meta2 > 8,
                        None => true,
                    }
            };
            while len < 8 {
                let Some(s) = largest(&slots[..len], &big) else { break };
                let first = bn[slots[s] as usize].first_index;
                slots[s] = first;
                slots[len] = first + 1;
                len += 1;
            }
            if let Terminal::Triangles { max_leaf, .. } = term {
                let max_leaf = *max_leaf;
                // 2. Absorb whole small subtrees (their canonical cut's leaves) while they fit,
                //    largest first: each saves a node of its own. Opening one only in part would
                //    make two half-empty nodes out of one.
                loop {
                    let free = (8 - len) as u32;
                    let fits = |nd: &Bvh2Node| nd.meta1 > max_leaf && nd.meta2 - 1 <= free;
                    let Some(s) = largest(&slots[..len], &fits) else { break };
                    let mut cut = Vec::with_capacity(8);
                    canonical_cut(bvh2, slots[s], max_leaf, &mut cut);
                    slots[s] = cut[0];
                    for &c in &cut[1..] {
                        slots[len] = c;
                        len += 1;
                    }
                }
                // 3. Spare slots split leaves (largest first): a box test costs nothing extra
                //    in the eight-wide node test, a triangle test does.
                while len < 8 {
                    let small = |nd: &Bvh2Node| nd.prim_count == 0 && nd.meta1 <= max_leaf;
                    let Some(s) = largest(&slots[..len], &small) else { break };
                    let first = bn[slots[s] as usize].first_index;
                    slots[s] = first;
                    slots[len] = first + 1;
                    len += 1;
                }
            }
        }
        let mut node = Node8::EMPTY;
        let bb = bn[b as usize].aabb();
        let pad = (bb.max - bb.min).to_array().map(|e| e * (1.0 / 1048576.0));
        let mut inner = Vec::new();
        for (s, &i) in slots[..len].iter().enumerate() {
            let nd = &bn[i as usize];
            let child = if term.is_terminal(nd) {
                match term {
                    Terminal::Triangles { order, first_base, .. } => {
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
                inner.push((idx, i));
                idx
            };
            node.set_slot(s, child, nd.aabb().min.into(), nd.aabb().max.into(), pad);
        }
        nodes[at as usize] = node;
        // Depth first, first child first.
        work.extend(inner.into_iter().rev());
    }
}

/// The canonical cut of BVH2 node `i` (its maximal subtrees of ≤ `max_leaf` triangles, left to
/// right) into `out`.
fn canonical_cut(bvh2: &Bvh2, i: u32, max_leaf: u32, out: &mut Vec<u32>) {
    let mut stack = vec![i];
    while let Some(j) = stack.pop() {
        let nd = &bvh2.nodes[j as usize];
        if nd.prim_count > 0 || nd.meta1 <= max_leaf {
            out.push(j);
        } else {
            stack.push(nd.first_index + 1);
            stack.push(nd.first_index);
        }
    }
}

/// Append the primitive ids under BVH2 node `i` (left to right) to `order`.
fn gather(bvh2: &Bvh2, i: u32, order: &mut Vec<u32>) {
    let mut stack = vec![i];
    while let Some(j) = stack.pop() {
        let nd = &bvh2.nodes[j as usize];
        if nd.prim_count > 0 {
            let f = nd.first_index as usize;
            order.extend_from_slice(&bvh2.primitive_indices[f..f + nd.prim_count as usize]);
        } else {
            stack.push(nd.first_index + 1);
            stack.push(nd.first_index);
        }
    }
}

/// Hand the heap memory freed by the chunk builds back to the system before the triangle data
/// (48 bytes per triangle) is allocated: glibc keeps freed blocks below its (dynamic, up to
/// 32 MB) mmap threshold resident in its arenas, the rayon workers' ones included, so one
/// chunk's PLOC scratch stayed in the process's peak (≈ 15 bytes per triangle at 1e7, README
/// "Speed"). `malloc_trim(0)` returns the free pages of every arena. Other allocators: no-op.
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


//! Point-cloud and geometry operators: golden tests of the pinned behaviours
//! (DESIGN.md) on the CPU reference and the GPU, and agreement with
//! independent implementations (kiddo's k-d tree for kNN and radius search,
//! nalgebra's SVD for the rigid fit).

mod common;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use percept::conformance::sample_graph;
use percept::ops::boxes::{IouRotated, NmsRotated};
use percept::ops::geometry::{Kabsch, MeanShift, PoseDistance, UnprojectDepth, add_auc, horn_fit, rotation_zyx};
use percept::ops::neighbors::{BallQuery, Knn, Search, ThreeNn};
use percept::ops::pillars::{NO_PILLAR, PillarGrid, PillarScatterMax, Pillarize};
use percept::ops::points::{Fps, GroupPoints, RandomSample};
use percept::ops::testdata::{normal, uniform};
use percept::ops::{OpRef, Sample, Tol};
use percept::{CpuExecutor, GpuExecutor, Graph, Plan, Tensor};
use std::num::NonZero;
use std::sync::Arc;

/// Every output of `op` from the CPU reference and (if present) the GPU.
fn run(op: OpRef, inputs: Vec<Tensor>) -> Vec<Vec<Tensor>> {
    let s = Sample { name: "points".into(), op, inputs, tol: Tol::EXACT, edge_case: false };
    let plan = Plan::new(&sample_graph(&s).unwrap()).unwrap();
    let names: Vec<String> = (0..s.inputs.len()).map(|i| format!("in{i}")).collect();
    let feed: Vec<(&str, &Tensor)> = names.iter().map(|n| n.as_str()).zip(s.inputs.iter()).collect();
    let mut out = vec![CpuExecutor::new(&plan).run(&feed).unwrap().into_tensors()];
    if let Some(dev) = common::device() {
        out.push(GpuExecutor::new(dev, &plan).unwrap().run(&feed).unwrap().into_tensors());
    }
    out
}

fn pts(b: usize, v: &[[f32; 3]]) -> Tensor {
    Tensor::from_f32([b, v.len() / b, 3], v.iter().flatten().copied().collect()).unwrap()
}

fn u32s(t: &Tensor) -> Vec<u32> {
    t.as_u32().unwrap().to_vec()
}

fn f32v(t: &Tensor) -> Vec<f32> {
    t.as_f32().unwrap().to_vec()
}

const WHO: [&str; 2] = ["cpu", "gpu"];

#[test]
fn fps_starts_at_zero_breaks_ties_low_and_repeats_zero_past_the_count() {
    // Points on a line: 0, 1, 2, 3, 4 (equal gaps make ties).
    let line = pts(1, &[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [3.0, 0.0, 0.0], [4.0, 0.0, 0.0]]);
    for (k, out) in run(Arc::new(Fps { m: 4 }), vec![line]).iter().enumerate() {
        // From 0 the farthest is 4; then 2 (distance 2 from both); then 1 and 3 tie at 1: the lower wins.
        assert_eq!(u32s(&out[0]), [0, 4, 2, 1], "{}", WHO[k]);
    }
    let two = pts(2, &[[0.0; 3], [5.0, 0.0, 0.0], [1.0, 1.0, 1.0], [9.0; 3], [0.0; 3], [0.0; 3]]);
    let count = Tensor::from_u32([2], vec![2, 0]).unwrap();
    for (k, out) in run(Arc::new(Fps { m: 5 }), vec![two, count]).iter().enumerate() {
        assert_eq!(u32s(&out[0]), [0, 1, 0, 0, 0, 0, 0, 0, 0, 0], "{}", WHO[k]);
    }
}

#[test]
fn knn_orders_by_distance_then_index_and_repeats_the_last_neighbour() {
    // Query at the origin; points at distance 1 (indices 1 and 3), 0 (index 2), 2 (index 0).
    let cloud = pts(1, &[[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0; 3], [0.0, 0.0, -1.0]]);
    let q = pts(1, &[[0.0; 3]]);
    for search in [Search::Brute, Search::Grid] {
        for (k, out) in run(Arc::new(Knn { k: 6, search }), vec![q.clone(), cloud.clone()]).iter().enumerate() {
            assert_eq!(u32s(&out[0]), [2, 1, 3, 0, 0, 0], "{} {search:?}", WHO[k]);
            assert_eq!(f32v(&out[1]), [0.0, 1.0, 1.0, 4.0, 4.0, 4.0], "{} {search:?}", WHO[k]);
        }
        // An empty cloud (count 0): index 0, distance +inf.
        let count = Tensor::from_u32([1], vec![0]).unwrap();
        for out in run(Arc::new(Knn { k: 2, search }), vec![q.clone(), cloud.clone(), count]) {
            assert_eq!(u32s(&out[0]), [0, 0]);
            assert_eq!(f32v(&out[1]), [f32::INFINITY, f32::INFINITY]);
        }
    }
}

#[test]
fn knn_of_a_non_finite_query_lists_the_first_valid_indices_at_infinity() {
    // Every distance from a query with a NaN or infinite coordinate ranks as +inf, so the tie rule leaves the
    // first k valid indices; the kernels write that list without a search (grid) or a scan (brute force).
    let (nan, inf) = (f32::NAN, f32::INFINITY);
    let cloud = pts(1, &[[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0; 3], [0.0, 0.0, -1.0], [5.0; 3]]);
    let q = pts(1, &[[nan, 0.0, 0.0], [0.0; 3], [inf, 0.0, 0.0], [0.0, nan, -inf]]);
    for search in [Search::Brute, Search::Grid] {
        for (k, out) in run(Arc::new(Knn { k: 3, search }), vec![q.clone(), cloud.clone()]).iter().enumerate() {
            assert_eq!(u32s(&out[0]), [0, 1, 2, 2, 1, 3, 0, 1, 2, 0, 1, 2], "{} {search:?}", WHO[k]);
            let d = f32v(&out[1]);
            assert_eq!(d[3..6], [0.0, 1.0, 1.0], "{} {search:?}", WHO[k]);
            assert!(d[..3].iter().chain(&d[6..]).all(|&v| v == inf), "{} {search:?}: {d:?}", WHO[k]);
        }
        // Two valid points: the list repeats the last of them.
        let count = Tensor::from_u32([1], vec![2]).unwrap();
        for out in run(Arc::new(Knn { k: 3, search }), vec![q.clone(), cloud.clone(), count]) {
            assert_eq!(u32s(&out[0]), [0, 1, 1, 1, 0, 0, 0, 1, 1, 0, 1, 1], "{search:?}");
        }
    }
    // A cloud longer than one brute-force dispatch (its chunks carry the list over): the later chunks add nothing.
    let n = 70_000;
    let big: Vec<[f32; 3]> = (0..n).map(|i| [(i % 97) as f32, (i % 89) as f32, (i / 97) as f32 * 0.01]).collect();
    let q = pts(1, &[[nan; 3], [3.0, 4.0, 0.5]]);
    let outs: Vec<Vec<Tensor>> = [Search::Brute, Search::Grid]
        .into_iter()
        .flat_map(|search| run(Arc::new(Knn { k: 4, search }), vec![q.clone(), pts(1, &big)]))
        .collect();
    for out in &outs {
        assert_eq!(u32s(&out[0])[..4], [0, 1, 2, 3]);
        assert_eq!(u32s(&out[0]), u32s(&outs[0][0]));
        assert_eq!(f32v(&out[1]), f32v(&outs[0][1]));
    }
}

#[test]
fn ball_query_is_strict_in_index_order_and_fills_with_the_first_hit() {
    // radius 1: index 0 at distance exactly 1 is outside; 1, 3, 4 inside.
    let cloud = pts(1, &[[1.0, 0.0, 0.0], [0.5, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0; 3]]);
    let q = pts(1, &[[0.0; 3], [10.0, 10.0, 10.0]]);
    for search in [Search::Brute, Search::Grid] {
        for (k, out) in
            run(Arc::new(BallQuery { radius: 1.0, k: 5, search }), vec![q.clone(), cloud.clone()]).iter().enumerate()
        {
            assert_eq!(u32s(&out[0]), [1, 3, 4, 1, 1, 0, 0, 0, 0, 0], "{} {search:?}", WHO[k]);
            assert_eq!(u32s(&out[1]), [3, 0], "{} {search:?}", WHO[k]);
        }
        // k smaller than the hits: the first k in index order.
        for out in run(Arc::new(BallQuery { radius: 1.0, k: 2, search }), vec![q.clone(), cloud.clone()]) {
            assert_eq!(u32s(&out[0]), [1, 3, 0, 0]);
            assert_eq!(u32s(&out[1]), [2, 0]);
        }
    }
}

#[test]
fn three_nn_weights_are_normalised_inverse_distances() {
    let cloud = pts(1, &[[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 4.0], [9.0, 9.0, 9.0]]);
    let q = pts(1, &[[0.0; 3]]);
    let mut g = Graph::new();
    let qv = g.input("q", percept::DType::F32, [1, 1, 3]).unwrap();
    let pv = g.input("p", percept::DType::F32, [1, 4, 3]).unwrap();
    let (idx, d2) = g.three_nn(qv, pv, None).unwrap();
    let w = g.three_interpolate_weights(d2).unwrap();
    g.output("idx", idx).unwrap();
    g.output("w", w).unwrap();
    let plan = Plan::new(&g).unwrap();
    let feed = [("q", &q), ("p", &cloud)];
    let mut results = vec![CpuExecutor::new(&plan).run(&feed).unwrap()];
    if let Some(dev) = common::device() {
        results.push(GpuExecutor::new(dev, &plan).unwrap().run(&feed).unwrap());
    }
    // 1 / d = 1, 1/2, 1/4 -> normalised 4/7, 2/7, 1/7.
    for r in results {
        assert_eq!(u32s(r.get("idx").unwrap()), [0, 1, 2]);
        let w = f32v(r.get("w").unwrap());
        for (a, b) in w.iter().zip([4.0 / 7.0, 2.0 / 7.0, 1.0 / 7.0]) {
            assert!((a - b).abs() < 1e-6, "{w:?}");
        }
    }
}

#[test]
fn knn_and_ball_query_agree_exactly_with_kiddo() {
    let (n, m) = (6000, 700);
    let cloud = uniform([2, n, 3], -20.0, 20.0, 3100);
    let queries = uniform([2, m, 3], -21.0, 21.0, 3101);
    let (c, q) = (cloud.as_f32().unwrap(), queries.as_f32().unwrap());
    let (k, radius) = (16, 3.0f32);
    let knn = run(Arc::new(Knn { k, search: Search::Auto }), vec![queries.clone(), cloud.clone()]);
    let ball = run(Arc::new(BallQuery { radius, k: 32, search: Search::Auto }), vec![queries.clone(), cloud.clone()]);
    let brute = run(Arc::new(Knn { k, search: Search::Brute }), vec![queries.clone(), cloud.clone()]);
    for b in 0..2 {
        let entries: Vec<[f32; 3]> =
            (0..n).map(|i| [c[(b * n + i) * 3], c[(b * n + i) * 3 + 1], c[(b * n + i) * 3 + 2]]).collect();
        let tree: ImmutableKdTree<f32, 3> = ImmutableKdTree::new_from_slice(&entries).unwrap();
        for qi in 0..m {
            let p = [q[(b * m + qi) * 3], q[(b * m + qi) * 3 + 1], q[(b * m + qi) * 3 + 2]];
            let want: Vec<u32> = tree
                .query(&p)
                .nearest_n::<SquaredEuclidean<f32>>(NonZero::new(k).unwrap())
                .execute()
                .iter()
                .map(|r| r.item)
                .collect();
            let mut hits: Vec<u32> = tree
                .query(&p)
                .within::<SquaredEuclidean<f32>>(radius * radius)
                .exclusive_boundaries()
                .execute()
                .iter()
                .map(|r| r.item)
                .collect();
            hits.sort_unstable();
            hits.truncate(32);
            let o = (b * m + qi) * k;
            for (who, res) in knn.iter().chain(&brute).enumerate() {
                assert_eq!(&u32s(&res[0])[o..o + k], want.as_slice(), "knn cloud {b} query {qi} ({who})");
            }
            for res in &ball {
                let got = u32s(&res[0]);
                let count = u32s(&res[1])[b * m + qi] as usize;
                assert_eq!(count, hits.len(), "ball query cloud {b} query {qi}");
                assert_eq!(&got[(b * m + qi) * 32..][..count], hits.as_slice(), "ball query cloud {b} query {qi}");
            }
        }
    }
}

/// pixel_knn on the XYZ maps of a rendered scene (3 views of 80 x 60, in the
/// first camera's frame, NaN without depth; two copies as two scenes, the
/// second with its left half blanked) gives kiddo's neighbours among the
/// valid pixels, as global pixel indices, on the grid and by brute force.
#[test]
fn pixel_knn_agrees_exactly_with_kiddo_on_rendered_maps() {
    use percept::ops::xyz_maps::PixelKnn;
    let one = percept::bench::xyz_maps::scene_maps(80, 60).unwrap();
    let (hw, pixels) = (80 * 60, 3 * 80 * 60);
    let mut m = one.as_f32().unwrap().to_vec();
    m.extend_from_slice(one.as_f32().unwrap());
    for e in pixels..2 * pixels {
        if e % 80 < 40 {
            let at = (e / hw) * 3 * hw + e % hw;
            m[at] = f32::NAN;
        }
    }
    let maps = Tensor::from_f32([6, 3, 60, 80], m.clone()).unwrap();
    let pixel = |e: usize| {
        let at = (e / hw) * 3 * hw + e % hw;
        [m[at], m[at + hw], m[at + 2 * hw]]
    };
    // Points near the surfaces: pixels of the first scene, moved by up to 1 cm.
    let n = 400;
    let jitter = uniform([2, n, 3], -0.01, 0.01, 3110);
    let q: Vec<f32> = (0..2 * n)
        .flat_map(|i| {
            let c = (0..).map(|j| pixel((i * 97 + j) % pixels)).find(|c| c[0].is_finite()).unwrap();
            (0..3).map(move |a| c[a]).collect::<Vec<_>>()
        })
        .zip(jitter.as_f32().unwrap())
        .map(|(c, d)| c + d)
        .collect();
    let points = Tensor::from_f32([2, n, 3], q.clone()).unwrap();
    let k = 16;
    let grid = run(Arc::new(PixelKnn { views: 3, k, search: Search::Auto }), vec![points.clone(), maps.clone()]);
    let brute = run(Arc::new(PixelKnn { views: 3, k, search: Search::Brute }), vec![points, maps]);
    for b in 0..2 {
        let valid: Vec<u32> = (b * pixels..(b + 1) * pixels)
            .filter(|&e| pixel(e).iter().all(|v| v.is_finite()))
            .map(|e| e as u32)
            .collect();
        let entries: Vec<[f32; 3]> = valid.iter().map(|&e| pixel(e as usize)).collect();
        let tree: ImmutableKdTree<f32, 3> = ImmutableKdTree::new_from_slice(&entries).unwrap();
        for qi in 0..n {
            let p = [q[(b * n + qi) * 3], q[(b * n + qi) * 3 + 1], q[(b * n + qi) * 3 + 2]];
            let want: Vec<u32> = tree
                .query(&p)
                .nearest_n::<SquaredEuclidean<f32>>(NonZero::new(k).unwrap())
                .execute()
                .iter()
                .map(|r| valid[r.item as usize])
                .collect();
            let o = (b * n + qi) * k;
            for (who, res) in grid.iter().chain(&brute).enumerate() {
                assert_eq!(&u32s(&res[0])[o..o + k], want.as_slice(), "scene {b} point {qi} ({who})");
            }
        }
    }
}

#[test]
fn random_sample_draws_without_replacement_and_repeats_the_first_past_the_count() {
    let count = Tensor::from_u32([3], vec![100, 3, 0]).unwrap();
    let outs = run(Arc::new(RandomSample { n: 100, m: 50, seed: 11 }), vec![count.clone()]);
    for out in &outs {
        let v = u32s(&out[0]);
        let mut first: Vec<u32> = v[..50].to_vec();
        first.sort_unstable();
        first.dedup();
        assert_eq!(first.len(), 50, "distinct");
        assert!(v[..50].iter().all(|&i| i < 100));
        let second = &v[50..100];
        let mut s3: Vec<u32> = second[..3].to_vec();
        s3.sort_unstable();
        assert_eq!(s3, [0, 1, 2]);
        assert!(second[3..].iter().all(|&i| i == second[0]));
        assert!(v[100..].iter().all(|&i| i == 0));
    }
    assert_eq!(outs.first().map(|o| u32s(&o[0])), outs.last().map(|o| u32s(&o[0])));
    let other = run(Arc::new(RandomSample { n: 100, m: 50, seed: 12 }), vec![count]);
    assert_ne!(u32s(&outs[0][0]), u32s(&other[0][0]), "another seed, another sample");
}

#[test]
fn group_points_reads_zero_out_of_range() {
    let f = Tensor::from_f32([1, 2, 3], vec![1.0, 2.0, 3.0, 10.0, 20.0, 30.0]).unwrap();
    let idx = Tensor::from_u32([1, 2, 2], vec![2, 0, 7, 1]).unwrap();
    for out in run(Arc::new(GroupPoints), vec![f, idx]) {
        assert_eq!(f32v(&out[0]), [3.0, 1.0, 0.0, 2.0, 30.0, 10.0, 0.0, 20.0]);
    }
}

#[test]
fn pillarize_bins_half_open_caps_pillars_and_computes_nine_features() {
    // Grid 2 x 2 of 1 m pillars over [0, 2) x [0, 2) x [-1, 1).
    let grid = PillarGrid { range: [0.0, 0.0, -1.0, 2.0, 2.0, 1.0], size: [1.0, 1.0] };
    let p = Tensor::from_f32(
        [6, 4],
        vec![
            0.25, 0.5, 0.0, 0.1, // cell 0
            0.75, 0.5, 0.5, 0.2, // cell 0
            1.5, 1.5, -1.0, 0.3, // cell 3 (z = min is inside)
            2.0, 0.5, 0.0, 0.4, // x = max: outside
            0.5, 0.5, 1.0, 0.5, // z = max: outside
            0.5, 1.25, 0.0, 0.6, // cell 2
        ],
    )
    .unwrap();
    for (k, out) in run(Arc::new(Pillarize { grid, max_points: 10, seed: 0 }), vec![p.clone()]).iter().enumerate() {
        assert_eq!(u32s(&out[1]), [0, 0, 3, NO_PILLAR, NO_PILLAR, 2], "{}", WHO[k]);
        let f = f32v(&out[0]);
        // Point 0: mean of cell 0 is (0.5, 0.5, 0.25), centre (0.5, 0.5).
        assert_eq!(&f[..9], &[0.25, 0.5, 0.0, 0.1, -0.25, 0.0, -0.25, -0.25, 0.0], "{}", WHO[k]);
        assert!(f[27..45].iter().all(|&x| x == 0.0), "dropped points have zero features");
    }
    // T = 1: each pillar keeps one point; which one depends on the seed only.
    let crowded =
        Tensor::from_f32([40, 4], (0..40).flat_map(|i| [0.1 + 0.02 * i as f32, 0.5, 0.0, 0.0]).collect()).unwrap();
    let kept = |seed| {
        let outs = run(Arc::new(Pillarize { grid, max_points: 1, seed }), vec![crowded.clone()]);
        let v: Vec<Vec<u32>> = outs.iter().map(|o| u32s(&o[1])).collect();
        assert!(v.windows(2).all(|w| w[0] == w[1]), "cpu and gpu agree");
        v[0].iter().enumerate().filter(|&(_, &c)| c != NO_PILLAR).map(|(i, _)| i).collect::<Vec<_>>()
    };
    let (a, b) = (kept(1), kept(2));
    assert_eq!(a.len(), 1, "one point of cell 0 kept: {a:?}");
    assert_ne!(a, b, "the subset is random (seeded)");
    assert_eq!(a, kept(1));
}

#[test]
fn pillar_scatter_max_leaves_empty_cells_zero_and_masks_points_without_pillar() {
    let f = Tensor::from_f32([4, 2], vec![-3.0, 1.0, -2.0, 5.0, 100.0, 100.0, -1.0, -1.0]).unwrap();
    let pillar = Tensor::from_u32([4], vec![1, 1, NO_PILLAR, 2]).unwrap();
    for out in run(Arc::new(PillarScatterMax { nx: 2, ny: 2, channels_first: false }), vec![f, pillar]) {
        // Channel 0: cell 1 max(-3, -2) = -2, cell 2 -1; channel 1: 5 and -1; cells 0 and 3 empty.
        assert_eq!(f32v(&out[0]), [0.0, -2.0, -1.0, 0.0, 0.0, 5.0, -1.0, 0.0]);
    }
}

#[test]
fn mean_shift_finds_the_biggest_cluster_and_its_inliers() {
    let mut v = Vec::new();
    for i in 0..6 {
        v.push([1.0 + 0.01 * i as f32, 0.0, 0.0]);
    }
    for i in 0..3 {
        v.push([-1.0, 0.01 * i as f32, 0.0]);
    }
    v.push([5.0, 5.0, 5.0]);
    let p = pts(1, &v);
    for blurring in [false, true] {
        for out in run(Arc::new(MeanShift { bandwidth: 0.2, max_iter: 300, blurring }), vec![p.clone()]) {
            let mode = f32v(&out[0]);
            assert!((mode[0] - 1.025).abs() < 1e-3 && mode[1].abs() < 1e-3, "{mode:?}");
            assert_eq!(u32s(&out[1]), [1, 1, 1, 1, 1, 1, 0, 0, 0, 0]);
        }
    }
    // Two equal clusters: the one holding the lowest seed index wins; an empty mask gives 0.
    let p = pts(2, &[[0.0; 3], [3.0, 0.0, 0.0], [0.0; 3], [3.0, 0.0, 0.0]]);
    let mask = Tensor::from_u32([2, 2], vec![1, 1, 0, 0]).unwrap();
    for out in run(Arc::new(MeanShift { bandwidth: 0.2, max_iter: 300, blurring: false }), vec![p, mask]) {
        assert_eq!(f32v(&out[0]), [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(u32s(&out[1]), [1, 0, 0, 0]);
    }
}

#[test]
fn mean_shift_ignores_non_finite_votes_like_masked_ones() {
    // The cluster of the test above plus a NaN, an infinite and a half-NaN vote.
    let mut v: Vec<[f32; 3]> = (0..6).map(|i| [1.0 + 0.01 * i as f32, 0.0, 0.0]).collect();
    v.extend([[f32::NAN; 3], [f32::INFINITY, 0.0, 0.0], [1.0, f32::NAN, 0.0], [-1.0, 0.0, 0.0]]);
    for blurring in [false, true] {
        for out in run(Arc::new(MeanShift { bandwidth: 0.2, max_iter: 300, blurring }), vec![pts(1, &v)]) {
            let mode = f32v(&out[0]);
            assert!((mode[0] - 1.025).abs() < 1e-3 && mode[1].abs() < 1e-3, "{mode:?}");
            assert_eq!(u32s(&out[1]), [1, 1, 1, 1, 1, 1, 0, 0, 0, 0]);
        }
    }
    // Nothing but NaN: no valid vote, mode 0 and no inliers.
    for out in
        run(Arc::new(MeanShift { bandwidth: 0.2, max_iter: 300, blurring: false }), vec![pts(1, &[[f32::NAN; 3]; 4])])
    {
        assert_eq!(f32v(&out[0]), [0.0; 3]);
        assert_eq!(u32s(&out[1]), [0; 4]);
    }
}

/// The Kabsch-Umeyama fit by nalgebra's SVD (f64): R = V diag(1, 1, det) U^T.
fn svd_fit(src: &[[f64; 3]], dst: &[[f64; 3]], w: &[f64]) -> (nalgebra::Matrix3<f64>, nalgebra::Vector3<f64>) {
    use nalgebra::{Matrix3, Vector3};
    let ws: f64 = w.iter().sum();
    let cs = src.iter().zip(w).fold(Vector3::zeros(), |a, (s, w)| a + Vector3::from(*s) * *w) / ws;
    let cd = dst.iter().zip(w).fold(Vector3::zeros(), |a, (d, w)| a + Vector3::from(*d) * *w) / ws;
    let h = src.iter().zip(dst).zip(w).fold(Matrix3::zeros(), |a, ((s, d), w)| {
        a + (Vector3::from(*s) - cs) * (Vector3::from(*d) - cd).transpose() * *w
    });
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
    let det = (vt.transpose() * u.transpose()).determinant().signum();
    let r = vt.transpose() * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, det)) * u.transpose();
    (r, cd - r * cs)
}

#[test]
fn kabsch_agrees_with_an_svd_fit_and_flags_degenerate_input() {
    let src = normal([32, 8, 3], 3200);
    let noise = normal([32, 8, 3], 3201);
    let w = uniform([32, 8], 0.1, 2.0, 3202);
    let (s, z, wv) = (src.as_f32().unwrap(), noise.as_f32().unwrap(), w.as_f32().unwrap());
    let mut dst = Vec::new();
    for b in 0..32 {
        let r = rotation_zyx(0.2 * b as f64, 1.0 - 0.05 * b as f64, 0.3);
        for i in 0..8 {
            let x = &s[(b * 8 + i) * 3..][..3];
            for a in 0..3 {
                let y = r[a * 3] * x[0] as f64
                    + r[a * 3 + 1] * x[1] as f64
                    + r[a * 3 + 2] * x[2] as f64
                    + 0.5
                    + 0.02 * z[(b * 8 + i) * 3 + a] as f64;
                // Problem 5 is a mirror image: the fit must stay a rotation.
                dst.push(if b == 5 && a == 2 { -y as f32 } else { y as f32 });
            }
        }
    }
    let dst = Tensor::from_f32([32, 8, 3], dst).unwrap();
    let d = dst.as_f32().unwrap();
    let outs = run(Arc::new(Kabsch), vec![src.clone(), dst.clone(), w.clone()]);
    for b in 0..32 {
        let p = |v: &[f32]| (0..8).map(|i| [0, 1, 2].map(|a| v[(b * 8 + i) * 3 + a] as f64)).collect::<Vec<_>>();
        let wb: Vec<f64> = wv[b * 8..][..8].iter().map(|&x| x as f64).collect();
        let (r_svd, t_svd) = svd_fit(&p(s), &p(d), &wb);
        let (r, t, deg) = horn_fit(&p(s), &p(d), Some(&wb));
        assert!(!deg);
        for i in 0..9 {
            assert!((r[i] - r_svd[(i / 3, i % 3)]).abs() < 1e-5, "CPU rotation {b}");
        }
        for a in 0..3 {
            assert!((t[a] - t_svd[a]).abs() < 1e-5, "CPU translation {b}");
        }
        for (k, out) in outs.iter().enumerate() {
            let (rg, tg) = (f32v(&out[0]), f32v(&out[1]));
            for i in 0..9 {
                assert!(
                    (rg[b * 9 + i] as f64 - r_svd[(i / 3, i % 3)]).abs() < 1e-5,
                    "{} rotation {b}: {} vs {}",
                    WHO[k],
                    rg[b * 9 + i],
                    r_svd[(i / 3, i % 3)]
                );
            }
            for a in 0..3 {
                assert!((tg[b * 3 + a] as f64 - t_svd[a]).abs() < 1e-5, "{} translation {b}", WHO[k]);
            }
            let m = nalgebra::Matrix3::from_row_slice(&rg[b * 9..][..9].iter().map(|&x| x as f64).collect::<Vec<_>>());
            assert!((m.determinant() - 1.0).abs() < 1e-5, "det R = +1");
        }
    }
    // Collinear, coincident and zero-weight problems: flagged, identity, never NaN.
    let line: Vec<[f32; 3]> = (0..4).map(|i| [i as f32, 2.0 * i as f32, 0.5]).collect();
    let same = vec![[1.0f32, 1.0, 1.0]; 4];
    let good: Vec<[f32; 3]> = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let src = pts(3, &[line.clone(), same, good.clone()].concat());
    let dst = pts(3, &[line, good.clone(), good].concat());
    let w = Tensor::from_f32([3, 4], vec![1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, -1.0]).unwrap();
    for out in run(Arc::new(Kabsch), vec![src, dst, w]) {
        assert_eq!(u32s(&out[2]), [1, 1, 1]);
        let r = f32v(&out[0]);
        assert!(r.iter().all(|x| x.is_finite()) && f32v(&out[1]).iter().all(|x| x.is_finite()));
        assert_eq!(&r[..9], &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
    }
}

#[test]
fn add_s_forgives_a_symmetry_that_add_does_not() {
    // A square in the xy plane is symmetric under a 90 degree turn about z.
    let model = Tensor::from_f32([4, 3], vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0]).unwrap();
    let eye = Tensor::from_f32([1, 3, 3], vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]).unwrap();
    let turn = Tensor::from_f32([1, 3, 3], vec![0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]).unwrap();
    let t = Tensor::from_f32([1, 3], vec![0.1, 0.2, 0.3]).unwrap();
    for (symmetric, want) in [(false, 2f32.sqrt()), (true, 0.0)] {
        for out in run(
            Arc::new(PoseDistance { symmetric }),
            vec![model.clone(), turn.clone(), t.clone(), eye.clone(), t.clone()],
        ) {
            let d = f32v(&out[0])[0];
            assert!((d - want).abs() < 1e-6, "symmetric={symmetric}: {d}");
        }
    }
    assert_eq!(add_auc(&[0.0; 4], 0.1), 1.0);
    assert_eq!(add_auc(&[0.2; 4], 0.1), 0.0);
    // Half the poses exact, half beyond: half the area.
    assert!((add_auc(&[0.0, 0.0, 0.5, 0.5], 0.1) - 0.5).abs() < 1e-6);
    // Distances spread evenly over [0, 0.1]: about half.
    let even: Vec<f32> = (0..1000).map(|i| 0.1 * i as f32 / 1000.0).collect();
    assert!((add_auc(&even, 0.1) - 0.5).abs() < 2e-3);
}

#[test]
fn unprojection_follows_the_pinhole_model() {
    let depth = Tensor::from_f32([1, 2, 2], vec![2.0, 0.0, 1.0, -1.0]).unwrap();
    let k = Tensor::from_f32([1, 3, 3], vec![2.0, 0.0, 0.5, 0.0, 4.0, 0.5, 0.0, 0.0, 1.0]).unwrap();
    let pose = Tensor::from_f32(
        [1, 4, 4],
        vec![1.0, 0.0, 0.0, 10.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0],
    )
    .unwrap();
    for out in run(Arc::new(UnprojectDepth), vec![depth, k, pose]) {
        // (u, v) = (0, 0), z = 2: x = (0 - 0.5) / 2 * 2 = -0.5, y = (0 - 0.5) / 4 * 2 = -0.25; then x + 10.
        assert_eq!(f32v(&out[0]), [9.5, -0.25, 2.0, 0.0, 0.0, 0.0, 9.75, 0.125, 1.0, 0.0, 0.0, 0.0]);
        assert_eq!(u32s(&out[1]), [1, 0, 1, 0]);
    }
}

#[test]
fn rotated_iou_of_coincident_contained_touching_and_turned_boxes() {
    let a = Tensor::from_f32([1, 5], vec![0.0, 0.0, 4.0, 2.0, 0.3]).unwrap();
    let b = Tensor::from_f32(
        [5, 5],
        vec![
            0.0,
            0.0,
            4.0,
            2.0,
            0.3, // coincident
            0.0,
            0.0,
            2.0,
            1.0,
            0.3, // contained: 2 / 8
            4.0 * 0.955_336_5,
            4.0 * 0.295_520_2,
            4.0,
            2.0,
            0.3, // touching end to end
            0.0,
            0.0,
            4.0,
            2.0,
            0.3 + std::f32::consts::PI, // turned half a turn: the same box
            0.0,
            0.0,
            0.0,
            2.0,
            0.0, // zero area
        ],
    )
    .unwrap();
    for out in run(Arc::new(IouRotated { dims: 5 }), vec![a, b]) {
        let iou = f32v(&out[0]);
        for (got, want) in iou.iter().zip([1.0, 0.25, 0.0, 1.0, 0.0]) {
            assert!((got - want).abs() < 1e-5, "{iou:?}");
        }
    }
    // 3D: the same footprint, half the height overlapping -> 1 / 3.
    let a = Tensor::from_f32([1, 7], vec![0.0, 0.0, 0.0, 4.0, 2.0, 2.0, 0.0]).unwrap();
    let b = Tensor::from_f32([1, 7], vec![0.0, 0.0, 1.0, 4.0, 2.0, 2.0, 0.0]).unwrap();
    for out in run(Arc::new(IouRotated { dims: 7 }), vec![a, b]) {
        assert!((f32v(&out[0])[0] - 1.0 / 3.0).abs() < 1e-6);
    }
}

#[test]
fn nms_is_greedy_by_score_with_ties_to_the_lowest_index() {
    // Boxes 0 and 1 coincide with equal scores: 0 is kept, 1 suppressed; box 2 overlaps 0 by 1/3 (kept at 0.5).
    let boxes = Tensor::from_f32(
        [4, 5],
        vec![0.0, 0.0, 2.0, 2.0, 0.0, 0.0, 0.0, 2.0, 2.0, 0.0, 1.0, 0.0, 2.0, 2.0, 0.0, 10.0, 10.0, 1.0, 1.0, 0.0],
    )
    .unwrap();
    let scores = Tensor::from_f32([4], vec![0.9, 0.9, 0.95, f32::NAN]).unwrap();
    for out in run(Arc::new(NmsRotated { iou_threshold: 0.5, max_out: 5 }), vec![boxes.clone(), scores.clone()]) {
        assert_eq!(u32s(&out[0]), [2, 0, 3, u32::MAX, u32::MAX]);
        assert_eq!(u32s(&out[1]), [3]);
    }
    // A lower threshold suppresses box 0 (IoU 1/3 > 0.3 with box 2); max_out cuts the list.
    for out in run(Arc::new(NmsRotated { iou_threshold: 0.3, max_out: 2 }), vec![boxes, scores]) {
        assert_eq!(u32s(&out[0]), [2, 3]);
        assert_eq!(u32s(&out[1]), [2]);
    }
}

#[test]
fn nms_refuses_more_boxes_than_its_block_list_holds() {
    let n = NmsRotated::MAX_BOXES + 1;
    let mut g = Graph::new();
    let boxes = g.input("boxes", percept::DType::F32, [n, 5]).unwrap();
    let scores = g.input("scores", percept::DType::F32, [n]).unwrap();
    let err = g.nms_rotated(boxes, scores, 0.5, 10).unwrap_err().to_string();
    assert!(err.contains("exceed the limit of 131072"), "{err}");
}

#[test]
fn three_nn_matches_knn_with_three() {
    let q = normal([2, 20, 3], 3300);
    let p = normal([2, 50, 3], 3301);
    let a = run(Arc::new(ThreeNn { search: Search::Auto }), vec![q.clone(), p.clone()]);
    let b = run(Arc::new(Knn { k: 3, search: Search::Auto }), vec![q, p]);
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x, y);
    }
}

#[test]
fn empty_clouds_and_empty_box_lists_give_empty_or_filled_outputs() {
    let none = Tensor::from_f32([1, 0, 3], vec![]).unwrap();
    let q = pts(1, &[[0.0; 3], [1.0; 3]]);
    for search in [Search::Brute, Search::Grid] {
        for out in run(Arc::new(Knn { k: 3, search }), vec![q.clone(), none.clone()]) {
            assert_eq!(u32s(&out[0]), [0; 6]);
            assert!(f32v(&out[1]).iter().all(|d| *d == f32::INFINITY));
        }
        for out in run(Arc::new(BallQuery { radius: 1.0, k: 2, search }), vec![q.clone(), none.clone()]) {
            assert_eq!(u32s(&out[0]), [0; 4]);
            assert_eq!(u32s(&out[1]), [0, 0]);
        }
        // No queries: empty outputs.
        for out in run(Arc::new(Knn { k: 3, search }), vec![Tensor::from_f32([1, 0, 3], vec![]).unwrap(), q.clone()]) {
            assert_eq!(out[0].dims(), &[1, 0, 3]);
        }
    }
    for out in run(Arc::new(Fps { m: 3 }), vec![none.clone()]) {
        assert_eq!(u32s(&out[0]), [0, 0, 0]);
    }
    let grid = PillarGrid { range: [0.0, 0.0, -1.0, 2.0, 2.0, 1.0], size: [1.0, 1.0] };
    for out in
        run(Arc::new(Pillarize { grid, max_points: 4, seed: 0 }), vec![Tensor::from_f32([0, 4], vec![]).unwrap()])
    {
        assert_eq!(out[0].dims(), &[0, 9]);
        assert_eq!(out[1].dims(), &[0]);
    }
    for out in run(
        Arc::new(PillarScatterMax { nx: 2, ny: 1, channels_first: false }),
        vec![Tensor::from_f32([0, 3], vec![]).unwrap(), Tensor::from_u32([0], vec![]).unwrap()],
    ) {
        assert_eq!(f32v(&out[0]), [0.0; 6]);
    }
    let no_boxes = Tensor::from_f32([0, 5], vec![]).unwrap();
    for out in run(
        Arc::new(NmsRotated { iou_threshold: 0.5, max_out: 3 }),
        vec![no_boxes.clone(), Tensor::from_f32([0], vec![]).unwrap()],
    ) {
        assert_eq!(u32s(&out[0]), [u32::MAX; 3]);
        assert_eq!(u32s(&out[1]), [0]);
    }
    let one = Tensor::from_f32([1, 5], vec![0.0, 0.0, 1.0, 1.0, 0.0]).unwrap();
    for out in run(Arc::new(IouRotated { dims: 5 }), vec![no_boxes, one]) {
        assert_eq!(out[0].dims(), &[0, 1]);
    }
}

#[test]
fn grid_search_refuses_a_pile_too_large_to_search_and_brute_force_beyond_the_limit() {
    // 200k queries on 200k identical points: every query must scan all of
    // them (4e10 visits). The GPU grid fails the run before searching; the
    // CPU reference refuses the B M N pairs; neither returns a partial answer.
    let n = 200_000;
    let pile = Tensor::from_f32([1, n, 3], vec![1.5; 3 * n]).unwrap();
    let s = Sample {
        name: "pile".into(),
        op: Arc::new(Knn { k: 4, search: Search::Grid }),
        inputs: vec![pile.clone(), pile],
        tol: Tol::EXACT,
        edge_case: true,
    };
    let plan = Plan::new(&sample_graph(&s).unwrap()).unwrap();
    let feed: Vec<(&str, &Tensor)> = vec![("in0", &s.inputs[0]), ("in1", &s.inputs[1])];
    let cpu = CpuExecutor::new(&plan).run(&feed).expect_err("the CPU reference refuses").to_string();
    assert!(cpu.contains("more than the limit of 4294967296"), "{cpu}");
    if let Some(dev) = common::device() {
        let gpu =
            GpuExecutor::new(dev, &plan).unwrap().run(&feed).expect_err("the grid search fails the run").to_string();
        assert!(gpu.contains("would visit more than 4294967296 points") && gpu.contains("identical"), "{gpu}");
    }
    // Brute force is refused when the graph is built.
    let mut g = Graph::new();
    let q = g.input("q", percept::DType::F32, [1, 70_000, 3]).unwrap();
    let p = g.input("p", percept::DType::F32, [1, 70_000, 3]).unwrap();
    let err = g.apply(Arc::new(Knn { k: 1, search: Search::Brute }), &[q, p]).expect_err("refused").to_string();
    assert!(err.contains("brute force would compare 1 x 70000 x 70000"), "{err}");
    let big = g.input("big", percept::DType::F32, [1, 5_000_000, 3]).unwrap();
    let err = g.apply(Arc::new(Knn { k: 1, search: Search::Grid }), &[q, big]).expect_err("refused").to_string();
    assert!(err.contains("at most 4194304 points"), "{err}");
}

#[test]
fn fps_refuses_a_non_finite_valid_point_and_names_it() {
    // Point 5 of cloud 1 is NaN: refused on both executors with the same words.
    let mut v = normal([2, 40, 3], 7).as_f32().unwrap().to_vec();
    v[(40 + 5) * 3 + 1] = f32::NAN;
    v[(40 + 30) * 3] = f32::INFINITY;
    let p = Tensor::from_f32([2, 40, 3], v.clone()).unwrap();
    for n in [40, 3000] {
        // Also the bucketed path (n >= 2048): the same cloud padded with finite points.
        let mut w = v.clone();
        let p = if n == 40 {
            p.clone()
        } else {
            let mut big = normal([2, n, 3], 8).as_f32().unwrap().to_vec();
            big[..120].copy_from_slice(&w[..120]);
            big[n * 3..n * 3 + 120].copy_from_slice(&w.split_off(120));
            Tensor::from_f32([2, n, 3], big).unwrap()
        };
        let s = Sample {
            name: "fps".into(),
            op: Arc::new(Fps { m: 8 }),
            inputs: vec![p],
            tol: Tol::EXACT,
            edge_case: false,
        };
        let plan = Plan::new(&sample_graph(&s).unwrap()).unwrap();
        let feed: Vec<(&str, &Tensor)> = vec![("in0", &s.inputs[0])];
        let want = "fps: point 5 of cloud 1 has a non-finite coordinate";
        let cpu = CpuExecutor::new(&plan).run(&feed).expect_err("refused").to_string();
        assert!(cpu.contains(want), "{cpu}");
        if let Some(dev) = common::device() {
            let gpu = GpuExecutor::new(dev, &plan).unwrap().run(&feed).expect_err("the run fails").to_string();
            assert!(gpu.contains(want), "{gpu}");
        }
    }
    // Past the count, a NaN is not a point of the cloud: no error.
    let mut v = normal([1, 10, 3], 9).as_f32().unwrap().to_vec();
    v[27] = f32::NAN;
    let count = Tensor::from_u32([1], vec![9]).unwrap();
    for out in run(Arc::new(Fps { m: 4 }), vec![Tensor::from_f32([1, 10, 3], v).unwrap(), count]) {
        assert!(u32s(&out[0]).iter().all(|&i| i < 9));
    }
}

#[test]
fn kabsch_ignores_correspondences_with_non_finite_values() {
    // Six good correspondences of a known motion plus a NaN source, an
    // infinite destination and a NaN weight: the fit equals the fit of the six.
    let src = normal([1, 9, 3], 3300).as_f32().unwrap().to_vec();
    let r = rotation_zyx(0.4, -0.2, 0.9);
    let mut dst = Vec::new();
    for i in 0..9 {
        for a in 0..3 {
            dst.push((0..3).map(|c| r[a * 3 + c] * src[i * 3 + c] as f64).sum::<f64>() as f32 + 0.25);
        }
    }
    let mut src_bad = src.clone();
    src_bad[6 * 3] = f32::NAN;
    dst[7 * 3 + 2] = f32::INFINITY;
    let mut w = vec![1.0f32; 9];
    w[8] = f32::NAN;
    let bad = run(
        Arc::new(Kabsch),
        vec![
            Tensor::from_f32([1, 9, 3], src_bad).unwrap(),
            Tensor::from_f32([1, 9, 3], dst.clone()).unwrap(),
            Tensor::from_f32([1, 9], w).unwrap(),
        ],
    );
    let good = run(
        Arc::new(Kabsch),
        vec![
            Tensor::from_f32([1, 6, 3], src[..18].to_vec()).unwrap(),
            Tensor::from_f32([1, 6, 3], dst[..18].to_vec()).unwrap(),
        ],
    );
    for (b, g) in bad.iter().zip(&good) {
        for (x, y) in f32v(&b[0]).iter().chain(&f32v(&b[1])).zip(f32v(&g[0]).iter().chain(&f32v(&g[1]))) {
            assert!(x.is_finite() && (x - y).abs() < 1e-5, "{x} vs {y}");
        }
        assert_eq!(u32s(&b[2]), [0], "not degenerate");
    }
}

#[test]
fn rotated_iou_is_zero_for_invalid_boxes_symmetric_and_exact_for_huge_ones() {
    let iou = |dims: usize, a: Vec<f32>, b: Vec<f32>| -> Vec<Vec<f32>> {
        let (n, m) = (a.len() / dims, b.len() / dims);
        run(
            Arc::new(IouRotated { dims }),
            vec![Tensor::from_f32([n, dims], a).unwrap(), Tensor::from_f32([m, dims], b).unwrap()],
        )
        .iter()
        .map(|o| f32v(&o[0]))
        .collect()
    };
    let good = vec![0.0, 0.0, 2.0, 1.0, 0.3];
    // A negative length, a zero width, NaN and infinite values: IoU 0 in both argument orders.
    for bad in [
        vec![0.0, 0.0, -2.0, 1.0, 0.3],
        vec![0.0, 0.0, 2.0, 0.0, 0.3],
        vec![f32::NAN, 0.0, 2.0, 1.0, 0.3],
        vec![0.0, 0.0, f32::INFINITY, 1.0, 0.3],
        vec![0.0, 0.0, 2.0, 1.0, f32::NAN],
    ] {
        for (x, y) in [(good.clone(), bad.clone()), (bad.clone(), good.clone()), (bad.clone(), bad.clone())] {
            for out in iou(5, x, y) {
                assert_eq!(out, [0.0], "{bad:?}");
            }
        }
    }
    // Huge and tiny but finite boxes: coincident gives 1, half-overlapping 1/3, on both executors.
    for scale in [1e30f32, 1e-30, 1.0] {
        let a = vec![0.0, 0.0, 2.0 * scale, 2.0 * scale, 0.0];
        let b = vec![scale, 0.0, 2.0 * scale, 2.0 * scale, 0.0];
        for out in iou(5, [a.clone(), a.clone()].concat(), [a.clone(), b].concat()) {
            assert_eq!(out[0], 1.0, "scale {scale}");
            assert!((out[1] - 1.0 / 3.0).abs() < 1e-6, "scale {scale}: {}", out[1]);
        }
    }
    // 3D: a negative height is invalid; a huge box has IoU 1 with itself.
    let a3 = vec![0.0, 0.0, 0.0, 2.0, 1.0, 1.5, 0.2];
    let neg_h = vec![0.0, 0.0, 0.0, 2.0, 1.0, -1.5, 0.2];
    for out in iou(7, [a3.clone(), neg_h.clone()].concat(), [neg_h, a3.clone()].concat()) {
        assert_eq!(out, [0.0, 1.0, 0.0, 0.0]);
    }
    let huge: Vec<f32> = a3.iter().enumerate().map(|(k, v)| if k == 6 { *v } else { v * 1e30 }).collect();
    for out in iou(7, huge.clone(), huge) {
        assert!((out[0] - 1.0).abs() < 1e-6, "{out:?}");
    }
}

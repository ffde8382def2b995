use burn::tensor::{Device, Distribution, Tensor};

fn main() {
    let device = Device::default();
    let n = 512;
    let a = Tensor::<2>::random([n, n], Distribution::Default, &device);
    let b = Tensor::<2>::random([n, n], Distribution::Default, &device);
    // Warm-up (autotune picks its kernel on the first calls).
    for _ in 0..10 {
        let _ = a.clone().matmul(b.clone()).into_data();
    }
    let mut times = Vec::new();
    for _ in 0..7 {
        let reps = 20;
        device.sync().ok();
        let t = std::time::Instant::now();
        let mut keep = Vec::new();
        for _ in 0..reps {
            keep.push(a.clone().matmul(b.clone()));
        }
        device.sync().ok();
        times.push(t.elapsed().as_secs_f64() / reps as f64);
        drop(keep);
    }
    times.sort_by(|x, y| x.partial_cmp(y).unwrap());
    let med = times[times.len() / 2];
    println!("burn-wgpu matmul 512^3: {:.3} ms, {:.1} GFLOP/s (median of {} batches of 20)", med * 1e3, 2.0 * (n * n * n) as f64 / med / 1e9, times.len());
}

//! Line charts as PNG (learning curves): one line per series over shared
//! axes with "nice" ticks (1, 2 or 5 times a power of ten), a legend, a
//! title and axis labels, drawn with the public-domain 8x8 bitmap font of
//! the `font8x8` crate at twice its size. Dashed lines mark reference
//! values (a baseline that does not train).

use image::{Rgb, RgbImage};

const WIDTH: u32 = 960;
const HEIGHT: u32 = 560;
/// Pixels per font pixel.
const SCALE: i64 = 2;
const CHAR: i64 = 8 * SCALE;
const LEFT: i64 = 120;
const RIGHT: i64 = 40;
const TOP: i64 = 48;
const BOTTOM: i64 = 72;
const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
const BLACK: Rgb<u8> = Rgb([20, 20, 20]);
const GRID: Rgb<u8> = Rgb([225, 225, 225]);
/// Matplotlib's tab10, the colours readers of learning curves know.
const PALETTE: [[u8; 3]; 8] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
];

#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    pub label: String,
    /// (x, y), drawn in order; non-finite y values break the line.
    pub points: Vec<(f64, f64)>,
    /// A reference line (dashed), e.g. a baseline that is not trained.
    pub dashed: bool,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Chart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    /// The y range; None: the data's, padded by 5%.
    pub y_range: Option<(f64, f64)>,
}

/// Ticks of 1, 2 or 5 times a power of ten covering [lo, hi], about `want` of them.
pub fn nice_ticks(lo: f64, hi: f64, want: usize) -> Vec<f64> {
    if hi <= lo || !lo.is_finite() || !hi.is_finite() {
        return vec![lo];
    }
    let raw = (hi - lo) / want.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * mag).find(|s| *s >= raw).unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|i| i as f64 * step).collect()
}

/// A tick value in few characters: 12k, 1.5M, 0.25, 3.0e-3.
pub fn tick_label(v: f64, step: f64) -> String {
    let a = v.abs();
    if a >= 1e6 && step >= 1e5 {
        trim(format!("{:.1}", v / 1e6)) + "M"
    } else if a >= 1e3 && step >= 100.0 {
        trim(format!("{:.1}", v / 1e3)) + "k"
    } else if a == 0.0 || (1e-2..1e4).contains(&a) {
        let decimals = (-step.log10().floor()).max(0.0) as usize;
        format!("{v:.decimals$}")
    } else {
        format!("{v:.1e}")
    }
}

fn trim(s: String) -> String {
    s.strip_suffix(".0").map(str::to_string).unwrap_or(s)
}

fn put(img: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, c);
    }
}

/// Calls `dot(i, row, col)` for every set pixel of the 8x8 glyphs of `s`
/// (character `i`); characters outside ASCII print as '?'.
fn glyph_dots(s: &str, mut dot: impl FnMut(i64, i64, i64)) {
    for (i, ch) in s.chars().enumerate() {
        let glyph = font8x8::legacy::BASIC_LEGACY[if ch.is_ascii() { ch as usize } else { b'?' as usize }];
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits >> col & 1 == 1 {
                    dot(i as i64, row as i64, col);
                }
            }
        }
    }
}

/// Text with its top-left corner at (x, y), each glyph pixel a SCALE x SCALE square.
fn text(img: &mut RgbImage, x: i64, y: i64, s: &str, c: Rgb<u8>) {
    glyph_dots(s, |i, row, col| {
        for dy in 0..SCALE {
            for dx in 0..SCALE {
                put(img, x + i * CHAR + col * SCALE + dx, y + row * SCALE + dy, c);
            }
        }
    });
}

/// Text rotated a quarter turn counter-clockwise (the y label): it starts at (x, y) and reads upwards.
fn text_up(img: &mut RgbImage, x: i64, y: i64, s: &str, c: Rgb<u8>) {
    glyph_dots(s, |i, row, col| {
        for dy in 0..SCALE {
            for dx in 0..SCALE {
                put(img, x + row * SCALE + dx, y - i * CHAR - col * SCALE - dy, c);
            }
        }
    });
}

fn text_width(s: &str) -> i64 {
    s.chars().count() as i64 * CHAR
}

/// A 2-px line from (x0, y0) to (x1, y1); `dash`: on/off in pixels along it (0: solid).
fn line(img: &mut RgbImage, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: Rgb<u8>, dash: f64) {
    let len = ((x1 - x0).powi(2) + (y1 - y0).powi(2)).sqrt();
    let steps = (len * 2.0).ceil().max(1.0) as usize;
    for i in 0..=steps {
        let t = i as f64 / steps as f64;
        if dash > 0.0 && ((t * len) / dash) as i64 % 2 == 1 {
            continue;
        }
        let (x, y) = (x0 + t * (x1 - x0), y0 + t * (y1 - y0));
        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            put(img, x.round() as i64 + dx - 1, y.round() as i64 + dy - 1, c);
        }
    }
}

impl Chart {
    fn x_bounds(&self) -> (f64, f64) {
        let xs = self.series.iter().flat_map(|s| s.points.iter().map(|p| p.0)).filter(|x| x.is_finite());
        let (lo, hi) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
        let lo = lo.min(0.0);
        if hi > lo { (lo, hi) } else { (lo, lo + 1.0) }
    }

    fn y_bounds(&self) -> (f64, f64) {
        if let Some(r) = self.y_range {
            return r;
        }
        let ys = self.series.iter().flat_map(|s| s.points.iter().map(|p| p.1)).filter(|y| y.is_finite());
        let (lo, hi) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| (a.min(y), b.max(y)));
        if !lo.is_finite() {
            return (0.0, 1.0);
        }
        let pad = if hi > lo { 0.05 * (hi - lo) } else { 0.5 * lo.abs().max(1e-9) };
        (lo - pad, hi + pad)
    }

    /// The first text that would be cut off by the image's edge or the
    /// plot's frame: (which text, the text, the most characters that fit).
    /// `render` draws such a text clipped, so callers check first.
    pub fn text_too_long(&self) -> Option<(&'static str, &str, usize)> {
        let (w, h) = (WIDTH as i64, HEIGHT as i64);
        let (plot_w, plot_h) = (w - RIGHT - LEFT, h - BOTTOM - TOP);
        // The legend box: 48 px of line sample and gap, 12 px from the frame, 8 px of margin.
        let legend = plot_w - 48 - 12 - 8;
        let axes = [
            ("title", self.title.as_str(), w - 2 * CHAR),
            ("x label", self.x_label.as_str(), plot_w),
            ("y label", self.y_label.as_str(), plot_h),
        ];
        let texts = axes.into_iter().chain(self.series.iter().map(|s| ("legend label", s.label.as_str(), legend)));
        texts.map(|(what, t, room)| (what, t, (room / CHAR) as usize)).find(|(_, t, most)| t.chars().count() > *most)
    }

    pub fn render(&self) -> RgbImage {
        let mut img = RgbImage::from_pixel(WIDTH, HEIGHT, WHITE);
        let (w, h) = (WIDTH as i64, HEIGHT as i64);
        let (px0, px1, py0, py1) = (LEFT, w - RIGHT, TOP, h - BOTTOM);
        let (xlo, xhi) = self.x_bounds();
        let (ylo, yhi) = self.y_bounds();
        let to_px = |x: f64, y: f64| -> (f64, f64) {
            (
                px0 as f64 + (x - xlo) / (xhi - xlo) * (px1 - px0) as f64,
                py1 as f64 - (y - ylo) / (yhi - ylo) * (py1 - py0) as f64,
            )
        };
        let xt = nice_ticks(xlo, xhi, 6);
        let yt = nice_ticks(ylo, yhi, 6);
        let xstep = if xt.len() > 1 { xt[1] - xt[0] } else { 1.0 };
        let ystep = if yt.len() > 1 { yt[1] - yt[0] } else { 1.0 };
        for &x in &xt {
            let (sx, _) = to_px(x, ylo);
            line(&mut img, (sx, py0 as f64), (sx, py1 as f64), GRID, 0.0);
            let l = tick_label(x, xstep);
            text(&mut img, sx as i64 - text_width(&l) / 2, py1 + 8, &l, BLACK);
        }
        for &y in &yt {
            let (_, sy) = to_px(xlo, y);
            line(&mut img, (px0 as f64, sy), (px1 as f64, sy), GRID, 0.0);
            let l = tick_label(y, ystep);
            text(&mut img, px0 - 8 - text_width(&l), sy as i64 - CHAR / 2, &l, BLACK);
        }
        // The frame, then the data clipped to it.
        for (a, b) in
            [((px0, py0), (px1, py0)), ((px1, py0), (px1, py1)), ((px1, py1), (px0, py1)), ((px0, py1), (px0, py0))]
        {
            line(&mut img, (a.0 as f64, a.1 as f64), (b.0 as f64, b.1 as f64), BLACK, 0.0);
        }
        for (i, s) in self.series.iter().enumerate() {
            let c = Rgb(PALETTE[i % PALETTE.len()]);
            let dash = if s.dashed { 8.0 } else { 0.0 };
            for pair in s.points.windows(2) {
                let (a, b) = (pair[0], pair[1]);
                if [a.0, a.1, b.0, b.1].iter().all(|v| v.is_finite()) {
                    let (pa, pb) = (to_px(a.0, a.1.clamp(ylo, yhi)), to_px(b.0, b.1.clamp(ylo, yhi)));
                    line(&mut img, pa, pb, c, dash);
                }
            }
            // A dot on every measured point (not on reference lines): the reader sees where the evaluations were.
            for p in s.points.iter().filter(|p| !s.dashed && p.1.is_finite()) {
                let (x, y) = to_px(p.0, p.1.clamp(ylo, yhi));
                for dy in -2..=2 {
                    for dx in -2..=2 {
                        put(&mut img, x.round() as i64 + dx, y.round() as i64 + dy, c);
                    }
                }
            }
        }
        // Legend, top right inside the frame.
        let lw = self.series.iter().map(|s| text_width(&s.label)).max().unwrap_or(0) + 48;
        let (lx, mut ly) = (px1 - lw - 12, py0 + 12);
        for (i, s) in self.series.iter().enumerate() {
            let c = Rgb(PALETTE[i % PALETTE.len()]);
            for y in ly - 4..ly + CHAR + 4 {
                for x in lx - 8..lx + lw {
                    put(&mut img, x, y, WHITE);
                }
            }
            let mid = (ly + CHAR / 2) as f64;
            line(&mut img, (lx as f64, mid), (lx as f64 + 32.0, mid), c, if s.dashed { 6.0 } else { 0.0 });
            text(&mut img, lx + 40, ly, &s.label, BLACK);
            ly += CHAR + 8;
        }
        text(&mut img, (w - text_width(&self.title)) / 2, 14, &self.title, BLACK);
        text(&mut img, (px0 + px1) / 2 - text_width(&self.x_label) / 2, h - CHAR - 14, &self.x_label, BLACK);
        text_up(&mut img, 12, (py0 + py1) / 2 + text_width(&self.y_label) / 2, &self.y_label, BLACK);
        img
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(nice_ticks(0.0, 256_000.0, 6), vec![0.0, 50_000.0, 100_000.0, 150_000.0, 200_000.0, 250_000.0]);
        let t = nice_ticks(0.031, 0.058, 6);
        assert!(t.first().unwrap() >= &0.031 && t.last().unwrap() <= &0.058 && t.len() >= 3, "{t:?}");
        assert_eq!(tick_label(150_000.0, 50_000.0), "150k");
        assert_eq!(tick_label(1_500_000.0, 500_000.0), "1.5M");
        assert_eq!(tick_label(0.035, 0.005), "0.035");
        assert_eq!(tick_label(35.0, 5.0), "35");
    }

    #[test]
    fn texts_that_would_be_cut_off_are_named() {
        let mut chart = Chart {
            title: "t".repeat(58),
            x_label: "x".into(),
            y_label: "y".repeat(27),
            series: vec![Series { label: "a".repeat(45), points: vec![(0.0, 1.0)], dashed: false }],
            y_range: None,
        };
        assert_eq!(chart.text_too_long(), None);
        chart.title.push('t');
        assert_eq!(chart.text_too_long(), Some(("title", "t".repeat(59).as_str(), 58)));
        chart.title.pop();
        chart.y_label.push('y');
        assert_eq!(chart.text_too_long().map(|t| (t.0, t.2)), Some(("y label", 27)));
        chart.y_label.pop();
        chart.series[0].label.push('a');
        assert_eq!(chart.text_too_long().map(|t| (t.0, t.2)), Some(("legend label", 45)));
    }

    #[test]
    fn each_series_is_drawn_in_its_colour() {
        let chart = Chart {
            title: "t".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            series: vec![
                Series { label: "a".into(), points: vec![(0.0, 1.0), (10.0, 2.0)], dashed: false },
                Series { label: "b".into(), points: vec![(0.0, 2.0), (10.0, 1.0)], dashed: true },
            ],
            y_range: None,
        };
        let img = chart.render();
        for c in &PALETTE[..2] {
            let n = img.pixels().filter(|p| p.0 == *c).count();
            assert!(n > 200, "colour {c:?} has {n} pixels");
        }
        assert_eq!(img.pixels().filter(|p| p.0 == PALETTE[2]).count(), 0);
    }
}

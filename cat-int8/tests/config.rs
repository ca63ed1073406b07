//! Configuration, shapes, counts and the arena plan.

mod common;

use cat_int8::config::{Activation, ConfigError, StageKind, UNetConfig};
use cat_int8::format::blob_bytes;
use cat_int8::plan::{MemoryReport, Plan};
use cat_int8::{arena_bytes, weight_bytes};

#[test]
fn paper_shapes_match_reference() {
    let shapes = UNetConfig::paper().shapes().unwrap();
    let st = shapes.stages();
    assert_eq!(st.len(), 14);
    // The paper's network: 96x128 (64), 48x64 (128), 24x32 (256), 12x16 (512),
    // 6x8 (512), 3x4 (512), 2x2 (512).
    let expected = [
        (64, 96, 128),
        (128, 48, 64),
        (256, 24, 32),
        (512, 12, 16),
        (512, 6, 8),
        (512, 3, 4),
        (512, 2, 2),
    ];
    for (i, &(c, h, w)) in expected.iter().enumerate() {
        let s = &st[i];
        assert_eq!(s.kind, StageKind::Down);
        assert_eq!(
            (s.out_channels, s.out_height, s.out_width),
            (c, h, w),
            "down {i}"
        );
        assert_eq!(s.kernel, if i == 6 { (3, 4) } else { (4, 4) });
        assert_eq!(s.norm.is_some(), i > 0);
    }
    assert_eq!(st[0].in_channels, 3);
    // Up path mirrors it with doubled (skip) input channels.
    for i in 0..7 {
        let up = &st[13 - i];
        assert_eq!(up.kind, StageKind::Up);
        assert_eq!(usize::from(up.level), i);
        assert_eq!(
            (up.out_height, up.out_width),
            (st[i].in_height, st[i].in_width)
        );
        let n = up.norm.unwrap();
        assert_eq!(n.activation, Activation::Relu);
        if i == 6 {
            assert_eq!((up.in_channels, n.parts()), (512, 1));
        } else {
            assert_eq!(up.in_channels, 2 * st[i].out_channels);
            assert_eq!((n.split, n.parts()), (st[i].out_channels, 2));
        }
    }
    // Last stage: InstanceNorm(128) -> ReLU -> ConvTranspose2d(128 -> 3).
    assert_eq!((st[13].in_channels, st[13].out_channels), (128, 3));
    assert_eq!((st[13].out_height, st[13].out_width), (192, 256));
    assert_eq!(st[1].norm.unwrap().activation, Activation::LeakyRelu);
}

#[test]
fn paper_parameter_count() {
    // By hand: down convs 14 289 920 weights + 2 496 biases, up convs
    // 25 434 112 + 1 987, norms 2 * (1 984 + 4 480).
    let n = UNetConfig::paper().parameter_count().unwrap();
    assert_eq!(
        n,
        14_289_920 + 2_496 + 25_434_112 + 1_987 + 2 * (1_984 + 4_480)
    );
    assert!((39_650_000..39_750_000).contains(&n), "about 39.7 M: {n}");
}

/// Brute-force count of the taps that land inside the input, stage by stage.
fn brute_force_macs(config: &UNetConfig) -> u64 {
    let mut total = 0u64;
    for s in config.shapes().unwrap().stages() {
        let (kh, kw) = s.kernel;
        let mut taps = 0u64;
        for y in 0..s.out_height as isize {
            for x in 0..s.out_width as isize {
                for ky in 0..kh as isize {
                    for kx in 0..kw as isize {
                        let inside = match s.kind {
                            StageKind::Down => {
                                let (iy, ix) = (2 * y + ky - 1, 2 * x + kx - 1);
                                iy >= 0
                                    && ix >= 0
                                    && iy < s.in_height as isize
                                    && ix < s.in_width as isize
                            }
                            StageKind::Up => (0..s.in_height as isize).any(|iy| {
                                2 * iy - 1 + ky == y
                                    && (0..s.in_width as isize).any(|ix| 2 * ix - 1 + kx == x)
                            }),
                        };
                        taps += u64::from(inside);
                    }
                }
            }
        }
        total += taps * (s.in_channels * s.out_channels) as u64;
    }
    total
}

#[test]
fn micro_numbers() {
    let c = UNetConfig::micro();
    let report = MemoryReport::new(&c).unwrap();
    println!("{report}");
    println!("{}", MemoryReport::new(&UNetConfig::paper()).unwrap());
    assert_eq!(report.macs, brute_force_macs(&c));
    // By hand: conv weights 128 + 2048 + 8192 + 32768 + 65536 + 49152 (down)
    // and 49152 + 131072 + 65536 + 16384 + 4096 + 256 (up).
    assert_eq!(weight_bytes(&c).unwrap(), 424_320);
    // Peak at up level 1: d0 (24 576) + [d1, u2] (2 * 12 288) + u1 (24 576).
    assert_eq!(arena_bytes(&c).unwrap(), 73_728);
    assert_eq!(report.blob_bytes, blob_bytes(&c).unwrap());
    assert!(report.blob_bytes > 424_320 && report.blob_bytes < 440_000);
    // Paper: peak at up level 1 as well: 786 432 + 2 * 393 216 + 786 432.
    assert_eq!(arena_bytes(&UNetConfig::paper()).unwrap(), 2_359_296);
}

#[test]
fn invalid_configs_are_rejected_with_the_field() {
    let base = UNetConfig::micro();
    let mut c = base;
    c.levels = 1;
    assert_eq!(c.validate(), Err(ConfigError::Levels(1)));
    c.levels = 11;
    assert_eq!(c.validate(), Err(ConfigError::Levels(11)));
    let mut c = base;
    c.base_features = 0;
    assert!(matches!(c.validate(), Err(ConfigError::Features { .. })));
    c.base_features = 128;
    assert!(matches!(c.validate(), Err(ConfigError::Features { .. })));
    let mut c = base;
    c.in_channels = 5;
    assert!(matches!(c.validate(), Err(ConfigError::Channels { .. })));
    let mut c = base;
    c.height = 0;
    assert!(matches!(c.validate(), Err(ConfigError::Size { .. })));
    let mut c = base;
    c.innermost_kernel = (5, 4);
    assert!(matches!(c.validate(), Err(ConfigError::InnermostKernel(_))));
    // 98 rows: 49 at level 1 is odd.
    let mut c = base;
    c.height = 98;
    let e = c.validate().unwrap_err();
    assert_eq!(
        e,
        ConfigError::NotReconstructible {
            level: 1,
            dimension: "height",
            size: 49,
            kernel: 4
        }
    );
    let msg = e.to_string();
    assert!(
        msg.contains("level 1") && msg.contains("height 49"),
        "{msg}"
    );
    // A (3, 4) innermost kernel needs an odd row count (6 -> 3 -> 5).
    let mut c = base;
    c.levels = 5;
    assert!(matches!(
        c.validate(),
        Err(ConfigError::NotReconstructible { level: 4, .. })
    ));
    c.innermost_kernel = (4, 4);
    assert!(c.validate().is_ok());
    let mut c = UNetConfig::paper();
    c.height = 4096;
    c.width = 4096;
    c.base_features = 1024;
    c.feature_cap = 1024;
    c.innermost_kernel = (4, 4);
    assert_eq!(c.validate(), Err(ConfigError::TooLarge));
    assert_eq!(arena_bytes(&c), Err(ConfigError::TooLarge));
}

/// Owner tags for a shadow simulation of the schedule.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Tag {
    Free,
    Image,
    Down(usize),
    Temp(usize),
    Up(usize),
}

fn fill(tags: &mut [Tag], r: cat_int8::plan::Region, t: Tag) {
    tags[r.range()].iter_mut().for_each(|x| *x = t);
}

fn holds(tags: &[Tag], offset: usize, len: usize, t: Tag) -> bool {
    tags[offset..offset + len].iter().all(|&x| x == t)
}

/// Replays the plan on byte tags: every read must find the tensor the
/// network semantics require, so a schedule that overwrote a live tensor fails.
fn check_plan(config: &UNetConfig) {
    let plan = Plan::new(config).unwrap();
    let shapes = *plan.shapes();
    let levels = config.levels as usize;
    let mut tags = vec![Tag::Free; plan.arena_bytes()];
    let d = |i: usize| shapes.stages()[i].output_len();
    fill(&mut tags, plan.input(), Tag::Image);
    for (s, step) in plan.stages().iter().enumerate() {
        let sh = shapes.stages()[s];
        assert!(step.input.end() <= tags.len() && step.output.end() <= tags.len());
        assert!(!step.input.overlaps(&step.output), "stage {s}");
        assert_eq!(step.input.len, sh.input_len());
        assert_eq!(step.output.len, sh.output_len());
        if s == 0 {
            assert!(holds(&tags, step.input.offset, step.input.len, Tag::Image));
            fill(&mut tags, step.output, Tag::Down(0));
        } else if s < levels {
            let from = step.copy_from.unwrap();
            assert!(holds(&tags, from.offset, from.len, Tag::Down(s - 1)));
            let norm = step.norm.unwrap();
            assert_eq!(norm, step.input);
            fill(&mut tags, norm, Tag::Temp(s));
            fill(&mut tags, step.output, Tag::Down(s));
        } else {
            let level = 2 * levels - 1 - s;
            let norm = step.norm.unwrap();
            assert_eq!(norm, step.input);
            if s == levels {
                assert!(holds(&tags, norm.offset, norm.len, Tag::Down(level)));
            } else {
                // The skip concatenation [d_i, u_(i+1)] must be contiguous.
                assert!(holds(&tags, norm.offset, d(level), Tag::Down(level)));
                assert!(holds(
                    &tags,
                    norm.offset + d(level),
                    d(level),
                    Tag::Up(level + 1)
                ));
            }
            fill(&mut tags, norm, Tag::Temp(s));
            fill(&mut tags, step.output, Tag::Up(level));
            if let Some(to) = step.move_to {
                let len = step.output.len;
                tags.copy_within(step.output.range(), to);
                assert!(holds(&tags, to, len, Tag::Up(level)));
            }
        }
    }
    let out = plan.output();
    assert!(holds(&tags, out.offset, out.len, Tag::Up(0)));
    // The plan's peak is actually reached by some region.
    let max_end = plan
        .stages()
        .iter()
        .flat_map(|s| [s.input.end(), s.output.end()])
        .chain([plan.input().end()])
        .max()
        .unwrap();
    assert_eq!(max_end, plan.arena_bytes());
}

#[test]
fn plan_keeps_every_live_tensor() {
    check_plan(&UNetConfig::micro());
    check_plan(&UNetConfig::paper());
    let mut rng = cat_int8::rng::SplitMix64::new(5);
    let mut checked = 0;
    while checked < 40 {
        let mut c = UNetConfig::micro();
        c.levels = rng.range_i64(2, 7) as u8;
        c.base_features = rng.range_i64(1, 16) as u16;
        c.feature_cap = c.base_features * rng.range_i64(1, 8) as u16;
        c.in_channels = rng.range_i64(1, 4) as u8;
        c.out_channels = rng.range_i64(1, 4) as u8;
        c.height = rng.range_i64(1, 200) as u16;
        c.width = rng.range_i64(1, 200) as u16;
        c.innermost_kernel = (rng.range_i64(1, 4) as u8, rng.range_i64(1, 4) as u8);
        if c.validate().is_ok() {
            check_plan(&c);
            checked += 1;
        }
    }
}

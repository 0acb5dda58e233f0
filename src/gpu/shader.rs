//! Assemble the batch shader: `shaders/batch.wgsl` with the effects' WGSL parts spliced in
//! (record loads, warps, per-sample terms, and one block per mesh order that carries a line).

use crate::batch::part::{Layout, WgslCtx, GLOBAL_WORDS};

pub const TEMPLATE: &str = concat!(
    include_str!("../../shaders/phase.wgsl"),
    include_str!("../../shaders/batch.wgsl")
);

fn indent(s: &str, n: usize) -> String {
    let pad = " ".repeat(n);
    s.lines().map(|l| format!("{pad}{l}\n")).collect()
}

/// The WGSL source for a model's layout.
pub fn assemble(layout: &Layout) -> String {
    let mut load = String::new();
    for i in 0..layout.stride {
        load +=
            &format!("    let pu{i} = cand[cb + {i}u];\n    let pf{i} = bitcast<f32>(pu{i});\n");
    }
    let _ = GLOBAL_WORDS;
    let (mut warp, mut sample, mut orders) = (String::new(), String::new(), String::new());
    for (off, p) in &layout.parts {
        let ctx = WgslCtx {
            base: *off,
            m: 0,
            j: 0,
        };
        if let Some(f) = &p.wgsl_warp {
            warp += &indent(&f(&ctx), 8);
        }
        if let Some(f) = &p.wgsl_sample {
            sample += &indent(&f(&ctx), 8);
        }
    }
    for &m in &layout.carriers {
        orders += &format!("        {{ // mesh order {m}\n            var env = 0.0;\n            var phu = 0u;\n            var phf = 0.0;\n");
        for (off, p) in &layout.parts {
            if let (Some(f), Some((lo, hi))) = (&p.wgsl_order, p.orders) {
                if m >= lo && m <= hi {
                    let ctx = WgslCtx {
                        base: *off,
                        m,
                        j: m - lo,
                    };
                    orders += &indent(&f(&ctx), 12);
                }
            }
        }
        orders += "            add += env * cos(u2rad(phu) + phf);\n        }\n";
    }
    TEMPLATE
        .replace("//@LOAD\n", &load)
        .replace("//@WARP\n", &warp)
        .replace("//@SAMPLE\n", &sample)
        .replace("//@ORDERS\n", &orders)
}

//! Property tests of the DSL: printing then parsing is the identity, the parser is total, and
//! the tolerant forms parse to the same program as the canonical one.

use cape_planner::dsl::{parse, Limits, Line, Op, Program};
use proptest::prelude::*;

fn agent() -> impl Strategy<Value = String> {
    "[A-Za-z_][A-Za-z0-9_.-]{0,20}"
}

/// Any finite value within `bound`, with the awkward ones (signed zero, subnormals, integers,
/// values right at the bound) well represented.
fn value(bound: f64) -> impl Strategy<Value = f64> {
    prop_oneof![
        -bound..=bound,
        (-1000i64..=1000).prop_map(move |i| (i as f64).clamp(-bound, bound)),
        Just(0.0),
        Just(-0.0),
        Just(bound),
        Just(-bound),
        Just(f64::MIN_POSITIVE),
        Just(-5e-324),
        Just(0.1 + 0.2),
        proptest::num::f64::NORMAL.prop_filter("in bound", move |v| v.abs() <= bound),
    ]
}

fn op(l: Limits) -> impl Strategy<Value = Op> {
    let idx = 0..=l.max_index;
    let len = l.max_abs_length;
    let ang = l.max_abs_angle;
    prop_oneof![
        idx.clone().prop_map(|index| Op::SelectPath { index }),
        (idx.clone(), value(len), value(len)).prop_map(|(step, dx, dy)| Op::ModifyTranslation {
            step,
            dx,
            dy
        }),
        (idx.clone(), value(ang)).prop_map(|(step, dtheta)| Op::ModifyRotation { step, dtheta }),
        (idx.clone(), 0..=l.max_wait).prop_map(|(step, t)| Op::Wait { step, t }),
        (
            idx,
            value(len),
            value(len),
            proptest::option::of(value(ang))
        )
            .prop_map(|(step, x, y, theta)| Op::InsertWaypoint { step, x, y, theta }),
    ]
}

fn program() -> impl Strategy<Value = Program> {
    let l = Limits::default();
    proptest::collection::vec((agent(), op(l)), 0..=l.max_lines).prop_map(Program::from_ops)
}

/// The same line written the way a model might: keywords in a rotated order, single quotes,
/// spacing, a trailing semicolon and comment.
fn tolerant(line: &Line, rot: usize) -> String {
    let mut args: Vec<String> = match line.op {
        Op::SelectPath { index } => vec![format!("path_index={index}")],
        Op::ModifyTranslation { step, dx, dy } => {
            vec![
                format!("step={step}"),
                format!("dx={dx:?}"),
                format!("dy={dy:e}"),
            ]
        }
        Op::ModifyRotation { step, dtheta } => {
            vec![format!("step = {step}.0"), format!("dtheta={dtheta:?}")]
        }
        Op::Wait { step, t } => vec![format!("step={step}"), format!("t={t}")],
        Op::InsertWaypoint { step, x, y, theta } => {
            let mut v = vec![
                format!("step={step}"),
                format!("x={x:?}"),
                format!("y={y:?}"),
            ];
            if let Some(t) = theta {
                v.push(format!("theta={t:?}"));
            }
            v
        }
    };
    args.push(format!("agent='{}'", line.agent));
    let n = args.len();
    args.rotate_left(rot % n);
    format!("  {}( {} );  # why not", line.op.name(), args.join(" ,"))
}

fn same_edits(a: &Program, b: &Program) -> bool {
    a.lines.len() == b.lines.len()
        && a.lines
            .iter()
            .zip(&b.lines)
            .all(|(x, y)| x.agent == y.agent && x.op == y.op)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// print → parse is the identity (line numbers and canonical source text included).
    #[test]
    fn print_parse_identity(p in program()) {
        let text = p.to_string();
        let back = parse(&text, Limits::default());
        prop_assert!(back.rejections.is_empty(), "{:?}\n{}", back.rejections, text);
        prop_assert_eq!(&back.program, &p);
        prop_assert_eq!(back.program.to_string(), text);
    }

    /// The tolerant spellings parse to the same edits as the canonical ones.
    #[test]
    fn tolerant_forms_agree(p in program(), rot in 0usize..5) {
        let text = format!(
            "```python\n{}\n```\n",
            p.lines.iter().map(|l| tolerant(l, rot)).collect::<Vec<_>>().join("\n\n")
        );
        let back = parse(&text, Limits::default());
        prop_assert!(back.rejections.is_empty(), "{:?}\n{}", back.rejections, text);
        prop_assert!(same_edits(&back.program, &p), "{}\n{}", text, back.program);
    }

    /// The parser is total, and whatever it accepts prints to a fixed point.
    #[test]
    fn parse_is_total_and_canonical(text in ".{0,400}", lines in proptest::collection::vec(".{0,80}", 0..20)) {
        for t in [text, lines.join("\n")] {
            let p = parse(&t, Limits::default());
            let l = Limits::default();
            prop_assert!(p.program.lines.len() <= l.max_lines);
            prop_assert!(p.rejections.len() <= 2 * l.max_lines + 1);
            let again = parse(&p.program.to_string(), Limits::default());
            prop_assert!(again.rejections.is_empty(), "{:?}", again.rejections);
            prop_assert!(same_edits(&again.program, &p.program));
        }
    }
}

#[test]
fn huge_input_is_bounded() {
    let text = "wait(1, 1, \"car_1\")\n".repeat(100_000);
    let p = parse(&text, Limits::default());
    assert_eq!(p.program.lines.len(), 64);
    assert_eq!(p.rejections.len(), 65);
    let one_line = "x".repeat(1_000_000);
    let p = parse(&one_line, Limits::default());
    assert_eq!(p.rejections.len(), 1);
    assert!(p.rejections[0].text.chars().count() <= 257);
}

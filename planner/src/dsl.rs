//! The CaPE path-editing DSL (design §5): parse, print, apply.
//!
//! A program is one call per line, in Python call syntax:
//!
//! ```text
//! select_path(1, "car_1")
//! wait(0, 3, "car_1")                      # let car_2 pass first
//! modify_translation(4, 0, -60, "car_1")   # keep a little further up
//! insert_waypoint(5, 1250, 900, 90, "car_1")
//! ```
//!
//! - [`parse`] is tolerant of what language models write (Markdown fences, comments, keyword
//!   arguments in any order, quotes of either kind, an unquoted agent name, trailing
//!   semicolons) and never fails as a whole: every line it cannot accept becomes a
//!   [`ParseRejection`] with a precise reason, and the rest of the program stands.
//! - [`Program`] and [`Line`] print canonically (`Display`); printing then parsing gives the
//!   same program back.
//! - [`apply`] runs a program on the planner's candidate paths without any safety check and
//!   returns the resulting timeline. The verifier ([`crate::verify`]) uses the same pieces,
//!   [`resolve_selection`] and [`EditSet`], to try each line on top of the accepted ones.
//!
//! Coordinates are map units in the map frame (origin top-left, +x right, +y down); angles are
//! degrees, positive clockwise on screen. Steps index the waypoints of the selected path as it
//! was selected: waypoint 0 is the current pose, waypoint `k` the pose after `k` steps.

use crate::geom::{heading_deg, steps_needed, subdivide, Path, Point, Pose};
use serde::{Deserialize, Serialize};
use std::fmt;

// ---------------------------------------------------------------------------------------------
// Limits
// ---------------------------------------------------------------------------------------------

/// Bounds on what a program may contain. Anything beyond them is rejected line by line, so a
/// hostile or confused model cannot make the parser, the editor or the verifier do unbounded
/// work.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Limits {
    /// Program lines considered (blank lines, comments and code fences do not count); later
    /// lines are rejected as "too many lines".
    pub max_lines: usize,
    /// Longest accepted line, in characters, not counting a trailing `#` comment.
    pub max_line_chars: usize,
    /// Largest `|x|`, `|y|`, `|dx|`, `|dy|`, map units.
    pub max_abs_length: f64,
    /// Largest `|dtheta|` and `|theta|`, degrees.
    pub max_abs_angle: f64,
    /// Largest `step` and `path_index`.
    pub max_index: usize,
    /// Largest `t` of one `wait`, steps.
    pub max_wait: usize,
    /// Longest timeline an edited path may have, steps; a line that would make it longer is
    /// rejected.
    pub max_timeline_steps: usize,
    /// Longest agent name, characters.
    pub max_agent_chars: usize,
}

impl Default for Limits {
    /// 64 lines of at most 256 characters; lengths within ±1e6 map units, angles within ±720°;
    /// steps and indices up to 10 000; waits up to 100 steps; timelines up to 2 000 steps;
    /// agent names up to 64 characters.
    fn default() -> Self {
        Limits {
            max_lines: 64,
            max_line_chars: 256,
            max_abs_length: 1e6,
            max_abs_angle: 720.0,
            max_index: 10_000,
            max_wait: 100,
            max_timeline_steps: 2_000,
            max_agent_chars: 64,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Program
// ---------------------------------------------------------------------------------------------

/// One DSL operation, without its agent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Op {
    /// `select_path(path_index, agent)`: start from candidate `index` (0-based).
    SelectPath {
        /// Candidate index, 0 = the shortest.
        index: usize,
    },
    /// `modify_translation(step, dx, dy, agent)`: waypoint `step` moves by `(dx, dy)` map
    /// units, keeping its heading.
    ModifyTranslation {
        /// Waypoint index in the selected path.
        step: usize,
        /// Shift along +x, map units.
        dx: f64,
        /// Shift along +y (down), map units.
        dy: f64,
    },
    /// `modify_rotation(step, dtheta, agent)`: waypoint `step` turns by `dtheta` degrees
    /// (positive = clockwise on screen).
    ModifyRotation {
        /// Waypoint index in the selected path.
        step: usize,
        /// Turn, degrees.
        dtheta: f64,
    },
    /// `wait(step, t, agent)`: after reaching waypoint `step`, stay there `t` more steps.
    Wait {
        /// Waypoint index in the selected path.
        step: usize,
        /// Extra steps spent standing at the waypoint.
        t: usize,
    },
    /// `insert_waypoint(step, x, y[, theta], agent)`: after waypoint `step`, go through
    /// `(x, y)`; without `theta` the new waypoint faces the direction of travel into it.
    InsertWaypoint {
        /// Waypoint index in the selected path the new waypoint follows.
        step: usize,
        /// Position along +x, map units.
        x: f64,
        /// Position along +y, map units.
        y: f64,
        /// Heading, degrees; `None` = the direction of travel.
        theta: Option<f64>,
    },
}

impl Op {
    /// The operation's DSL name, e.g. `modify_translation`.
    pub fn name(&self) -> &'static str {
        match self {
            Op::SelectPath { .. } => "select_path",
            Op::ModifyTranslation { .. } => "modify_translation",
            Op::ModifyRotation { .. } => "modify_rotation",
            Op::Wait { .. } => "wait",
            Op::InsertWaypoint { .. } => "insert_waypoint",
        }
    }

    /// The waypoint the operation refers to; `None` for `select_path`.
    pub fn step(&self) -> Option<usize> {
        match *self {
            Op::SelectPath { .. } => None,
            Op::ModifyTranslation { step, .. }
            | Op::ModifyRotation { step, .. }
            | Op::Wait { step, .. }
            | Op::InsertWaypoint { step, .. } => Some(step),
        }
    }
}

/// One accepted-syntax program line: the operation, the agent it is addressed to and where it
/// came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Line {
    /// The agent the line edits, as written.
    pub agent: String,
    /// The operation.
    pub op: Op,
    /// 1-based line number in the source text.
    pub line: usize,
    /// The source line as written, trimmed (a trailing comment included).
    pub text: String,
}

impl Line {
    /// A line with canonical source: `text` is the canonical printing, `line` is `line`.
    pub fn new(agent: impl Into<String>, op: Op, line: usize) -> Line {
        let mut l = Line {
            agent: agent.into(),
            op,
            line,
            text: String::new(),
        };
        l.text = l.to_string();
        l
    }
}

impl fmt::Display for Line {
    /// The canonical form: positional arguments, shortest round-tripping numbers, the agent
    /// in double quotes, e.g. `insert_waypoint(4, 1200, 850.5, "car_1")`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}(", self.op.name())?;
        match self.op {
            Op::SelectPath { index } => write!(f, "{index}")?,
            Op::ModifyTranslation { step, dx, dy } => {
                write!(f, "{step}, {}, {}", Num(dx), Num(dy))?
            }
            Op::ModifyRotation { step, dtheta } => write!(f, "{step}, {}", Num(dtheta))?,
            Op::Wait { step, t } => write!(f, "{step}, {t}")?,
            Op::InsertWaypoint { step, x, y, theta } => {
                write!(f, "{step}, {}, {}", Num(x), Num(y))?;
                if let Some(theta) = theta {
                    write!(f, ", {}", Num(theta))?;
                }
            }
        }
        write!(f, ", \"{}\")", self.agent)
    }
}

/// A number in its shortest round-tripping form; exponent notation only for values whose
/// plain form would be very long (tiny fractions).
struct Num(f64);

impl fmt::Display for Num {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let plain = format!("{}", self.0);
        if plain.len() <= 24 {
            f.write_str(&plain)
        } else {
            write!(f, "{:e}", self.0)
        }
    }
}

/// A program: its accepted-syntax lines in source order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Program {
    /// The lines, in source order.
    pub lines: Vec<Line>,
}

impl Program {
    /// A program of canonical lines numbered 1, 2, …
    pub fn from_ops<S: Into<String>>(ops: impl IntoIterator<Item = (S, Op)>) -> Program {
        Program {
            lines: ops
                .into_iter()
                .enumerate()
                .map(|(i, (agent, op))| Line::new(agent, op, i + 1))
                .collect(),
        }
    }
}

impl fmt::Display for Program {
    /// One canonical line per line, each ending in a newline.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for l in &self.lines {
            writeln!(f, "{l}")?;
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Parsing
// ---------------------------------------------------------------------------------------------

/// Why the parser rejected a line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParseError {
    /// The line is not a call at all (prose, an assignment, a heading…).
    #[error("not a DSL call (expected one call per line, e.g. wait(3, 2, \"car_1\"))")]
    NotACall,
    /// The called name is not a DSL operation.
    #[error("unknown operation `{0}` (expected select_path, modify_translation, modify_rotation, wait or insert_waypoint)")]
    UnknownOperation(String),
    /// The call's parenthesis is never closed.
    #[error("unclosed parenthesis")]
    Unclosed,
    /// Something follows the call on the same line.
    #[error("unexpected text after the call: `{0}` (one call per line)")]
    TrailingText(String),
    /// An argument is not a number, a quoted string or a plain name.
    #[error("unsupported argument `{0}` (arguments are numbers, quoted strings or plain names)")]
    BadArgument(String),
    /// A nested call or parenthesised expression as an argument.
    #[error("nested calls and parentheses are not supported in arguments")]
    Nested,
    /// Two commas with nothing between.
    #[error("empty argument")]
    EmptyArgument,
    /// A quoted string is never closed.
    #[error("unterminated string")]
    UnterminatedString,
    /// A positional argument follows a keyword argument.
    #[error("positional argument after keyword argument")]
    PositionalAfterKeyword,
    /// The keyword does not name a parameter of the operation.
    #[error("unknown argument `{name}` for {op} (expected {expected})")]
    UnknownArgument {
        /// The operation.
        op: &'static str,
        /// The keyword as written.
        name: String,
        /// The operation's parameters.
        expected: &'static str,
    },
    /// The same parameter is given twice.
    #[error("duplicate argument `{0}`")]
    DuplicateArgument(&'static str),
    /// A required parameter is missing.
    #[error("missing argument `{0}`")]
    MissingArgument(&'static str),
    /// More positional arguments than the operation takes.
    #[error("wrong arity: {op} takes ({expected}), got {got} arguments")]
    WrongArity {
        /// The operation.
        op: &'static str,
        /// Its parameters.
        expected: &'static str,
        /// How many arguments the line has.
        got: usize,
    },
    /// A parameter that needs a number got a name or string.
    #[error("argument `{param}` must be a number, got `{got}`")]
    NotANumber {
        /// The parameter.
        param: &'static str,
        /// What was written.
        got: String,
    },
    /// The agent argument is a number.
    #[error("argument `agent` must be an agent name, got `{0}`")]
    AgentNotAName(String),
    /// The agent name is empty, too long or has characters outside `A-Z a-z 0-9 _ - .`.
    #[error("invalid agent name `{0}` (letters, digits, _ - . only, at most {1} characters)")]
    BadAgentName(String, usize),
    /// NaN or an infinity (including a literal that overflows).
    #[error("argument `{param}` is not a finite number (`{got}`)")]
    NonFinite {
        /// The parameter.
        param: &'static str,
        /// What was written.
        got: String,
    },
    /// A step, index or wait with a fractional part.
    #[error("argument `{param}` must be a whole number, got {got}")]
    NotInteger {
        /// The parameter.
        param: &'static str,
        /// The value.
        got: f64,
    },
    /// A negative step, index or wait.
    #[error("argument `{param}` must not be negative, got {got}")]
    Negative {
        /// The parameter.
        param: &'static str,
        /// The value.
        got: f64,
    },
    /// A value beyond the limit for its parameter.
    #[error("argument `{param}` = {got} is beyond the limit of {limit}")]
    OutOfBounds {
        /// The parameter.
        param: &'static str,
        /// The value.
        got: f64,
        /// The largest magnitude allowed.
        limit: f64,
    },
    /// The line is longer than [`Limits::max_line_chars`].
    #[error("line too long ({len} characters, limit {limit})")]
    TooLong {
        /// Its length in characters (without a trailing comment).
        len: usize,
        /// The limit.
        limit: usize,
    },
    /// The program has more than [`Limits::max_lines`] lines.
    #[error("too many lines (limit {limit}); ignored")]
    TooManyLines {
        /// The limit.
        limit: usize,
    },
    /// The summary rejection for every line beyond the report cap.
    #[error("too many lines (limit {limit}); this and {more} later lines ignored")]
    ManyMoreLines {
        /// The limit.
        limit: usize,
        /// How many lines after this one were dropped without a report of their own.
        more: usize,
    },
}

/// A line the parser did not accept.
#[derive(Debug, Clone, PartialEq)]
pub struct ParseRejection {
    /// 1-based line number in the source.
    pub line: usize,
    /// The line as written, trimmed (and cut to the line length limit).
    pub text: String,
    /// Why it was rejected.
    pub reason: ParseError,
}

/// What [`parse`] made of a text: the accepted-syntax lines and the rejected ones.
#[derive(Debug, Clone, PartialEq)]
pub struct ParsedProgram {
    /// Lines with valid syntax, in source order (they may still be rejected when applied).
    pub program: Program,
    /// Lines that could not be parsed, in source order.
    pub rejections: Vec<ParseRejection>,
    /// The limits the text was parsed with; the editor and verifier apply the same ones.
    pub limits: Limits,
}

/// Parses a program text. Never fails as a whole: blank lines, comments and Markdown code
/// fences are skipped, every other line becomes either a [`Line`] or a [`ParseRejection`].
pub fn parse(text: &str, limits: Limits) -> ParsedProgram {
    let mut program = Program::default();
    let mut rejections = Vec::new();
    let mut counted = 0usize;
    // Lines beyond the cap get a report each up to another `max_lines`, then one summary.
    let report_cap = limits.max_lines.saturating_mul(2);
    let mut overflow_at: Option<(usize, String)> = None;
    let mut overflow_more = 0usize;
    for (i, raw) in text.lines().enumerate() {
        let number = i + 1;
        let trimmed = raw.trim();
        let code = strip_comment(trimmed).trim();
        let code = code.trim_end_matches(|c: char| c == ';' || c.is_whitespace());
        if code.is_empty() || code.starts_with("```") || code.starts_with("~~~") {
            continue;
        }
        counted += 1;
        if counted > limits.max_lines {
            if counted <= report_cap {
                rejections.push(ParseRejection {
                    line: number,
                    text: cut(trimmed, limits.max_line_chars),
                    reason: ParseError::TooManyLines {
                        limit: limits.max_lines,
                    },
                });
            } else if overflow_at.is_none() {
                overflow_at = Some((number, cut(trimmed, limits.max_line_chars)));
            } else {
                overflow_more += 1;
            }
            continue;
        }
        let len = code.chars().count();
        if len > limits.max_line_chars {
            rejections.push(ParseRejection {
                line: number,
                text: cut(trimmed, limits.max_line_chars),
                reason: ParseError::TooLong {
                    len,
                    limit: limits.max_line_chars,
                },
            });
            continue;
        }
        match parse_call(code, &limits) {
            Ok((agent, op)) => program.lines.push(Line {
                agent,
                op,
                line: number,
                text: trimmed.to_string(),
            }),
            Err(reason) => rejections.push(ParseRejection {
                line: number,
                text: trimmed.to_string(),
                reason,
            }),
        }
    }
    if let Some((line, text)) = overflow_at {
        rejections.push(ParseRejection {
            line,
            text,
            reason: ParseError::ManyMoreLines {
                limit: limits.max_lines,
                more: overflow_more,
            },
        });
    }
    ParsedProgram {
        program,
        rejections,
        limits,
    }
}

/// `s` cut to `max` characters, with an ellipsis when cut.
fn cut(s: &str, max: usize) -> String {
    match s.char_indices().nth(max) {
        None => s.to_string(),
        Some((i, _)) => format!("{}…", &s[..i]),
    }
}

/// The line without a `#` comment (a `#` inside quotes does not start one).
fn strip_comment(s: &str) -> &str {
    let mut quote: Option<char> = None;
    for (i, c) in s.char_indices() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None if c == '"' || c == '\'' => quote = Some(c),
            None if c == '#' => return &s[..i],
            None => {}
        }
    }
    s
}

/// A value as written in an argument.
#[derive(Debug, Clone, PartialEq)]
enum Value {
    /// A numeric literal (possibly non-finite after overflow, or `nan`/`inf`).
    Num(f64, String),
    /// A quoted string.
    Str(String),
    /// A plain name.
    Name(String),
}

impl Value {
    fn raw(&self) -> String {
        match self {
            Value::Num(_, r) => r.clone(),
            Value::Str(s) => format!("\"{s}\""),
            Value::Name(n) => n.clone(),
        }
    }
}

/// What kind of value a parameter takes.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    /// A step or candidate index: a whole number in `0..=max_index`.
    Index,
    /// A wait: a whole number in `0..=max_wait`.
    Wait,
    /// A coordinate or shift: finite, `|v| <= max_abs_length`.
    Length,
    /// An angle: finite, `|v| <= max_abs_angle`.
    Angle,
}

/// A parameter of an operation: its canonical name, accepted keywords, kind, optionality.
struct Param {
    name: &'static str,
    keywords: &'static [&'static str],
    kind: Kind,
    optional: bool,
}

const fn p(name: &'static str, keywords: &'static [&'static str], kind: Kind) -> Param {
    Param {
        name,
        keywords,
        kind,
        optional: false,
    }
}

/// The operations' numeric parameters, in positional order (the agent always comes last).
fn signature(op: &str) -> Option<(&'static str, &'static [Param], &'static str)> {
    const SELECT: &[Param] = &[p("path_index", &["path_index", "index"], Kind::Index)];
    const TRANSLATE: &[Param] = &[
        p("step", &["step"], Kind::Index),
        p("dx", &["dx"], Kind::Length),
        p("dy", &["dy"], Kind::Length),
    ];
    const ROTATE: &[Param] = &[
        p("step", &["step"], Kind::Index),
        p("dtheta", &["dtheta", "d_theta"], Kind::Angle),
    ];
    const WAIT: &[Param] = &[
        p("step", &["step"], Kind::Index),
        p("t", &["t", "time", "duration"], Kind::Wait),
    ];
    const INSERT: &[Param] = &[
        p("step", &["step"], Kind::Index),
        p("x", &["x"], Kind::Length),
        p("y", &["y"], Kind::Length),
        Param {
            name: "theta",
            keywords: &["theta"],
            kind: Kind::Angle,
            optional: true,
        },
    ];
    Some(match op {
        "select_path" => ("select_path", SELECT, "path_index, agent"),
        "modify_translation" => ("modify_translation", TRANSLATE, "step, dx, dy, agent"),
        "modify_rotation" => ("modify_rotation", ROTATE, "step, dtheta, agent"),
        "wait" => ("wait", WAIT, "step, t, agent"),
        "insert_waypoint" => ("insert_waypoint", INSERT, "step, x, y[, theta], agent"),
        _ => return None,
    })
}

const AGENT_KEYWORDS: &[&str] = &["agent", "agent_id"];

/// Parses one call (comment, surrounding whitespace and trailing semicolons already removed).
fn parse_call(code: &str, limits: &Limits) -> Result<(String, Op), ParseError> {
    // Tolerate a line wrapped in inline-code backticks.
    let code = code
        .strip_prefix('`')
        .and_then(|c| c.strip_suffix('`'))
        .map(str::trim)
        .unwrap_or(code);
    let name_end = code
        .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_' || c == '.'))
        .unwrap_or(code.len());
    let name = &code[..name_end];
    let rest = code[name_end..].trim_start();
    let starts_ident = name
        .chars()
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_');
    if !starts_ident || !rest.starts_with('(') {
        return Err(ParseError::NotACall);
    }
    let (op_name, params, expected) =
        signature(name).ok_or_else(|| ParseError::UnknownOperation(name.to_string()))?;
    let inner_and_after = &rest[1..];
    let close = find_close(inner_and_after)?;
    let inner = &inner_and_after[..close];
    let after = inner_and_after[close + 1..].trim();
    if !after.is_empty() {
        return Err(ParseError::TrailingText(after.to_string()));
    }
    let args = split_args(inner)?;

    // Bind arguments to parameters: numbers positionally in order, a trailing name or string
    // as the agent, then keywords by name.
    let mut values: Vec<Option<Value>> = vec![None; params.len()];
    let mut agent: Option<Value> = None;
    let mut seen_keyword = false;
    let mut next_positional = 0usize;
    let total = args.len();
    let positional = args.iter().filter(|(kw, _)| kw.is_none()).count();
    for (i, (kw, value)) in args.into_iter().enumerate() {
        match kw {
            None => {
                if seen_keyword {
                    return Err(ParseError::PositionalAfterKeyword);
                }
                let is_last = i + 1 == positional;
                let agentish = matches!(value, Value::Str(_) | Value::Name(_)) && !is_none(&value);
                // A name or string is the agent when it is the last positional argument, or
                // when it stands where only optional numbers could come.
                let fills_param = next_positional < params.len()
                    && !(agentish && (is_last || params[next_positional].optional));
                if fills_param {
                    values[next_positional] = Some(value);
                    next_positional += 1;
                } else if agent.is_none() && is_last {
                    agent = Some(value);
                } else {
                    return Err(ParseError::WrongArity {
                        op: op_name,
                        expected,
                        got: total,
                    });
                }
            }
            Some(k) => {
                seen_keyword = true;
                if AGENT_KEYWORDS.contains(&k.as_str()) {
                    if agent.is_some() {
                        return Err(ParseError::DuplicateArgument("agent"));
                    }
                    agent = Some(value);
                    continue;
                }
                let Some(idx) = params.iter().position(|p| p.keywords.contains(&k.as_str())) else {
                    return Err(ParseError::UnknownArgument {
                        op: op_name,
                        name: k,
                        expected,
                    });
                };
                if values[idx].is_some() {
                    return Err(ParseError::DuplicateArgument(params[idx].name));
                }
                values[idx] = Some(value);
            }
        }
    }

    let mut nums: [Option<f64>; 4] = [None; 4];
    for (i, (param, value)) in params.iter().zip(values).enumerate() {
        nums[i] = match value {
            None if param.optional => None,
            None => return Err(ParseError::MissingArgument(param.name)),
            Some(v) if param.optional && is_none(&v) => None,
            Some(v) => Some(number(param, v, limits)?),
        };
    }
    let agent = match agent {
        None => return Err(ParseError::MissingArgument("agent")),
        Some(Value::Num(_, raw)) => return Err(ParseError::AgentNotAName(raw)),
        Some(Value::Str(s) | Value::Name(s)) => s,
    };
    let valid_agent = !agent.is_empty()
        && agent.chars().count() <= limits.max_agent_chars
        && agent
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'));
    if !valid_agent {
        return Err(ParseError::BadAgentName(
            cut(&agent, limits.max_agent_chars),
            limits.max_agent_chars,
        ));
    }

    // Every required slot is filled, so the `unwrap_or` defaults below are never used.
    let n = |i: usize| nums[i].unwrap_or(0.0);
    let op = match op_name {
        "select_path" => Op::SelectPath {
            index: n(0) as usize,
        },
        "modify_translation" => Op::ModifyTranslation {
            step: n(0) as usize,
            dx: n(1),
            dy: n(2),
        },
        "modify_rotation" => Op::ModifyRotation {
            step: n(0) as usize,
            dtheta: n(1),
        },
        "wait" => Op::Wait {
            step: n(0) as usize,
            t: n(1) as usize,
        },
        _ => Op::InsertWaypoint {
            step: n(0) as usize,
            x: n(1),
            y: n(2),
            theta: nums[3],
        },
    };
    Ok((agent, op))
}

fn is_none(v: &Value) -> bool {
    matches!(v, Value::Name(n) if n == "None")
}

/// Checks a value against its parameter's kind and limits.
fn number(param: &Param, value: Value, limits: &Limits) -> Result<f64, ParseError> {
    let (v, raw) = match value {
        Value::Num(v, raw) => (v, raw),
        other => {
            return Err(ParseError::NotANumber {
                param: param.name,
                got: other.raw(),
            })
        }
    };
    if !v.is_finite() {
        return Err(ParseError::NonFinite {
            param: param.name,
            got: raw,
        });
    }
    let bound = match param.kind {
        Kind::Index => limits.max_index as f64,
        Kind::Wait => limits.max_wait as f64,
        Kind::Length => limits.max_abs_length,
        Kind::Angle => limits.max_abs_angle,
    };
    if matches!(param.kind, Kind::Index | Kind::Wait) {
        if v.fract() != 0.0 {
            return Err(ParseError::NotInteger {
                param: param.name,
                got: v,
            });
        }
        if v < 0.0 {
            return Err(ParseError::Negative {
                param: param.name,
                got: v,
            });
        }
    }
    if v.abs() > bound {
        return Err(ParseError::OutOfBounds {
            param: param.name,
            got: v,
            limit: bound,
        });
    }
    // `-0` as a step is 0.
    Ok(
        if v == 0.0 && matches!(param.kind, Kind::Index | Kind::Wait) {
            0.0
        } else {
            v
        },
    )
}

/// The byte offset of the `)` closing the call, in the text after its `(`.
fn find_close(s: &str) -> Result<usize, ParseError> {
    let mut quote: Option<char> = None;
    for (i, c) in s.char_indices() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None if c == '"' || c == '\'' => quote = Some(c),
            None if c == ')' => return Ok(i),
            None if c == '(' => return Err(ParseError::Nested),
            None => {}
        }
    }
    if quote.is_some() {
        Err(ParseError::UnterminatedString)
    } else {
        Err(ParseError::Unclosed)
    }
}

/// Splits the argument list at top-level commas into `(keyword, value)` pairs. A trailing
/// comma is allowed, as in Python.
fn split_args(inner: &str) -> Result<Vec<(Option<String>, Value)>, ParseError> {
    let mut pieces = Vec::new();
    let mut quote: Option<char> = None;
    let mut start = 0usize;
    for (i, c) in inner.char_indices() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None if c == '"' || c == '\'' => quote = Some(c),
            None if c == ',' => {
                pieces.push(&inner[start..i]);
                start = i + 1;
            }
            None => {}
        }
    }
    if quote.is_some() {
        return Err(ParseError::UnterminatedString);
    }
    let last = &inner[start..];
    if !last.trim().is_empty() || !pieces.is_empty() {
        pieces.push(last);
    }
    // A trailing comma leaves one empty last piece.
    if pieces.len() > 1 && pieces.last().is_some_and(|p| p.trim().is_empty()) {
        pieces.pop();
    }
    pieces.into_iter().map(parse_arg).collect()
}

/// One argument: `value` or `keyword = value`.
fn parse_arg(piece: &str) -> Result<(Option<String>, Value), ParseError> {
    let piece = piece.trim();
    if piece.is_empty() {
        return Err(ParseError::EmptyArgument);
    }
    let first_quote = piece.find(['"', '\'']).unwrap_or(piece.len());
    if let Some(eq) = piece[..first_quote].find('=') {
        let kw = piece[..eq].trim();
        let value = piece[eq + 1..].trim();
        let is_ident = !kw.is_empty()
            && kw
                .chars()
                .next()
                .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
            && kw.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
        if !is_ident || value.starts_with('=') {
            return Err(ParseError::BadArgument(piece.to_string()));
        }
        if value.is_empty() {
            return Err(ParseError::EmptyArgument);
        }
        return Ok((Some(kw.to_string()), parse_value(value)?));
    }
    Ok((None, parse_value(piece)?))
}

/// A literal: quoted string, number, non-finite word, or plain name.
fn parse_value(s: &str) -> Result<Value, ParseError> {
    let mut chars = s.chars();
    if let Some(q @ ('"' | '\'')) = chars.next() {
        let body = &s[1..];
        return match body.find(q) {
            Some(end) if end + 1 == body.len() => Ok(Value::Str(body[..end].to_string())),
            Some(_) => Err(ParseError::BadArgument(s.to_string())),
            None => Err(ParseError::UnterminatedString),
        };
    }
    if is_number_literal(s) {
        // The grammar check makes `parse` succeed; an overflow gives an infinity.
        return Ok(Value::Num(
            s.parse::<f64>().unwrap_or(f64::NAN),
            s.to_string(),
        ));
    }
    let unsigned = s.trim_start_matches(['+', '-']);
    let lower = unsigned.to_ascii_lowercase();
    if matches!(lower.as_str(), "nan" | "inf" | "infinity") {
        return Ok(Value::Num(f64::NAN, s.to_string()));
    }
    let is_name = s
        .chars()
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'));
    if is_name {
        Ok(Value::Name(s.to_string()))
    } else {
        Err(ParseError::BadArgument(s.to_string()))
    }
}

/// `[+-]? (digits [. digits?] | . digits) ([eE] [+-]? digits)?`
fn is_number_literal(s: &str) -> bool {
    let b = s.as_bytes();
    let mut i = 0;
    if i < b.len() && (b[i] == b'+' || b[i] == b'-') {
        i += 1;
    }
    let int_start = i;
    while i < b.len() && b[i].is_ascii_digit() {
        i += 1;
    }
    let int_digits = i - int_start;
    let mut frac_digits = 0;
    if i < b.len() && b[i] == b'.' {
        i += 1;
        let f = i;
        while i < b.len() && b[i].is_ascii_digit() {
            i += 1;
        }
        frac_digits = i - f;
    }
    if int_digits + frac_digits == 0 {
        return false;
    }
    if i < b.len() && (b[i] == b'e' || b[i] == b'E') {
        i += 1;
        if i < b.len() && (b[i] == b'+' || b[i] == b'-') {
            i += 1;
        }
        let e = i;
        while i < b.len() && b[i].is_ascii_digit() {
            i += 1;
        }
        if i == e {
            return false;
        }
    }
    i == b.len()
}

// ---------------------------------------------------------------------------------------------
// Applying
// ---------------------------------------------------------------------------------------------

/// Why a line with valid syntax cannot be applied to the selected path.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EditError {
    /// The planner gave no candidate paths.
    #[error("no candidate paths to edit")]
    NoCandidates,
    /// The line is addressed to another agent.
    #[error("line is for agent `{found}`, this program edits `{expected}`")]
    OtherAgent {
        /// The agent named in the line.
        found: String,
        /// The agent being edited.
        expected: String,
    },
    /// A `select_path` that is not the agent's first line.
    #[error("select_path must be the first line; candidate {selected} is already selected")]
    LateSelect {
        /// The candidate in use.
        selected: usize,
    },
    /// `select_path` names a candidate that does not exist.
    #[error("path_index {index} out of range ({count} candidates, 0..={last}); candidate 0 stays selected", last = count.saturating_sub(1))]
    SelectOutOfRange {
        /// The index asked for.
        index: usize,
        /// How many candidates there are.
        count: usize,
    },
    /// The step is not a waypoint of the selected path.
    #[error("step {step} out of range (the selected path has waypoints 0..={last})")]
    StepOutOfRange {
        /// The step asked for.
        step: usize,
        /// The last waypoint's index.
        last: usize,
    },
    /// An attempt to move or turn waypoint 0.
    #[error("waypoint 0 is the current pose: it may be waited at but not moved or rotated")]
    MovesStart,
    /// An attempt to move or turn the last waypoint.
    #[error("waypoint {0} is the goal: it may be waited at but not moved or rotated")]
    MovesGoal(usize),
    /// An insertion after the last waypoint.
    #[error("nothing can be inserted after waypoint {0}, the goal (a path ends at its goal)")]
    InsertAfterGoal(usize),
    /// The edit would make the timeline longer than [`Limits::max_timeline_steps`].
    #[error("the edited path would take {steps} steps, more than the limit of {limit}")]
    TimelineTooLong {
        /// Steps the timeline would have.
        steps: usize,
        /// The limit.
        limit: usize,
    },
}

/// A waypoint inserted after an original waypoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inserted {
    /// Position along +x, map units.
    pub x: f64,
    /// Position along +y, map units.
    pub y: f64,
    /// Heading, degrees; `None` = the direction of travel into it.
    pub theta: Option<f64>,
}

/// The edits made so far to one selected path, kept per original waypoint so every line is a
/// standalone edit in the original step numbering. Cloning it and adding one more edit
/// ([`EditSet::with`]) is cheap, which is how the verifier tries each line.
#[derive(Debug, Clone, PartialEq)]
pub struct EditSet<'a> {
    base: &'a [Pose],
    max_step: f64,
    max_timeline_steps: usize,
    /// Per waypoint: the accumulated `(dx, dy)` shift.
    offsets: Vec<(f64, f64)>,
    /// Per waypoint: the accumulated turn, degrees.
    turns: Vec<f64>,
    /// Per waypoint: extra steps spent standing there.
    waits: Vec<usize>,
    /// Per waypoint: waypoints inserted after it, in program order.
    inserts: Vec<Vec<Inserted>>,
}

impl<'a> EditSet<'a> {
    /// No edits yet on `base` (the selected candidate), which is split into steps of at most
    /// `max_step` map units when the timeline is built.
    pub fn new(base: &'a [Pose], max_step: f64, limits: &Limits) -> EditSet<'a> {
        let n = base.len();
        EditSet {
            base,
            max_step,
            max_timeline_steps: limits.max_timeline_steps,
            offsets: vec![(0.0, 0.0); n],
            turns: vec![0.0; n],
            waits: vec![0; n],
            inserts: vec![Vec::new(); n],
        }
    }

    /// The selected path as it was selected.
    pub fn base(&self) -> &'a [Pose] {
        self.base
    }

    /// True when no edit has been made.
    pub fn is_empty(&self) -> bool {
        self.offsets.iter().all(|&(dx, dy)| dx == 0.0 && dy == 0.0)
            && self.turns.iter().all(|&t| t == 0.0)
            && self.waits.iter().all(|&w| w == 0)
            && self.inserts.iter().all(Vec::is_empty)
    }

    /// This edit set plus `op`, or why `op` cannot be applied to the selected path.
    /// `select_path` is not an edit: it is handled by [`resolve_selection`] and rejected here
    /// as a late selection.
    pub fn with(&self, op: &Op) -> Result<EditSet<'a>, EditError> {
        let Some(last) = self.base.len().checked_sub(1) else {
            return Err(EditError::NoCandidates);
        };
        let step = match op.step() {
            None => return Err(EditError::LateSelect { selected: 0 }),
            Some(s) if s > last => return Err(EditError::StepOutOfRange { step: s, last }),
            Some(s) => s,
        };
        let mut next = self.clone();
        match *op {
            Op::ModifyTranslation { .. } | Op::ModifyRotation { .. } if step == 0 => {
                return Err(EditError::MovesStart)
            }
            Op::ModifyTranslation { .. } | Op::ModifyRotation { .. } if step == last => {
                return Err(EditError::MovesGoal(last))
            }
            Op::InsertWaypoint { .. } if step == last => {
                return Err(EditError::InsertAfterGoal(last))
            }
            Op::ModifyTranslation { dx, dy, .. } => {
                let o = &mut next.offsets[step];
                *o = (o.0 + dx, o.1 + dy);
            }
            Op::ModifyRotation { dtheta, .. } => next.turns[step] += dtheta,
            Op::Wait { t, .. } => next.waits[step] = next.waits[step].saturating_add(t),
            Op::InsertWaypoint { x, y, theta, .. } => {
                next.inserts[step].push(Inserted { x, y, theta })
            }
            Op::SelectPath { .. } => return Err(EditError::LateSelect { selected: 0 }),
        }
        let steps = next.step_count();
        if steps > self.max_timeline_steps {
            return Err(EditError::TimelineTooLong {
                steps,
                limit: self.max_timeline_steps,
            });
        }
        Ok(next)
    }

    /// The waypoints with the edits applied, before splitting long segments: each original
    /// waypoint (shifted and turned), repeated once per wait step, followed by the waypoints
    /// inserted after it.
    pub fn waypoints(&self) -> Vec<Pose> {
        let extra: usize =
            self.waits.iter().sum::<usize>() + self.inserts.iter().map(Vec::len).sum::<usize>();
        let mut out: Vec<Pose> = Vec::with_capacity(self.base.len() + extra);
        for (k, p) in self.base.iter().enumerate() {
            let (dx, dy) = self.offsets[k];
            let here = if dx == 0.0 && dy == 0.0 && self.turns[k] == 0.0 {
                *p
            } else {
                Pose::new(p.x + dx, p.y + dy, p.theta + self.turns[k])
            };
            out.push(here);
            for _ in 0..self.waits[k] {
                out.push(here);
            }
            for ins in &self.inserts[k] {
                let prev = out.last().copied().unwrap_or(here);
                let theta = match ins.theta {
                    Some(t) => t,
                    None => {
                        heading_deg(&prev.point(), &Point::new(ins.x, ins.y)).unwrap_or(prev.theta)
                    }
                };
                out.push(Pose::new(ins.x, ins.y, theta));
            }
        }
        out
    }

    /// How many steps [`EditSet::timeline`] would have, without building it.
    pub fn step_count(&self) -> usize {
        let wps = self.waypoints();
        wps.windows(2)
            .map(|w| steps_needed(w[0].distance(&w[1]), self.max_step))
            .fold(0usize, usize::saturating_add)
    }

    /// The timeline: entry `k` is the pose after `k` execution steps. Waits repeat a pose;
    /// any segment longer than `max_step` is split into the fewest equal steps no longer than
    /// `max_step` (by the motion model of [`Pose::lerp`]).
    pub fn timeline(&self) -> Vec<Pose> {
        subdivide(&self.waypoints(), self.max_step)
    }
}

/// Which candidate a program selects, decided before any other line is applied.
#[derive(Debug, Clone, PartialEq)]
pub struct Selection {
    /// The candidate in use (0 when none or an invalid one was asked for).
    pub index: usize,
    /// Position in [`Program::lines`] of the `select_path` line that selected it, if any.
    pub by_line: Option<usize>,
    /// Position in [`Program::lines`] of the agent's first line, if it has any.
    pub first_line: Option<usize>,
    /// Why the default was used, for the report.
    pub note: Option<String>,
}

/// How one program line relates to the selection, per [`Selection::judge`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Judged<'p> {
    /// The `select_path` line that made the selection.
    Selects,
    /// An edit to try on the selected path.
    Edit(&'p Op),
}

impl Selection {
    /// Decides a line: another agent's line and every `select_path` other than the one that
    /// selected are rejected, the rest are edits. `i` is the line's position in the program.
    pub fn judge<'p>(
        &self,
        i: usize,
        line: &'p Line,
        agent_id: &str,
        candidates: usize,
    ) -> Result<Judged<'p>, EditError> {
        if line.agent != agent_id {
            return Err(EditError::OtherAgent {
                found: line.agent.clone(),
                expected: agent_id.to_string(),
            });
        }
        if candidates == 0 {
            return Err(EditError::NoCandidates);
        }
        match line.op {
            Op::SelectPath { .. } if self.by_line == Some(i) => Ok(Judged::Selects),
            Op::SelectPath { index } if self.first_line == Some(i) => {
                Err(EditError::SelectOutOfRange {
                    index,
                    count: candidates,
                })
            }
            Op::SelectPath { .. } => Err(EditError::LateSelect {
                selected: self.index,
            }),
            ref op => Ok(Judged::Edit(op)),
        }
    }
}

/// Decides the selection per §5: the agent's first line, if it is an in-range `select_path`,
/// selects; otherwise candidate 0 is used and the note says why. Lines for other agents are
/// ignored here (they are rejected when judged).
pub fn resolve_selection(candidates: usize, program: &Program, agent_id: &str) -> Selection {
    let first_line = program.lines.iter().position(|l| l.agent == agent_id);
    let first = first_line.map(|i| (i, &program.lines[i]));
    match first {
        Some((i, l)) => match l.op {
            Op::SelectPath { index } if index < candidates => Selection {
                index,
                by_line: Some(i),
                first_line,
                note: None,
            },
            Op::SelectPath { index } => Selection {
                index: 0,
                by_line: None,
                first_line,
                note: Some(format!(
                    "select_path({index}) on line {} is out of range ({candidates} candidates); candidate 0 selected",
                    l.line
                )),
            },
            _ => Selection {
                index: 0,
                by_line: None,
                first_line,
                note: Some("no select_path first: candidate 0 selected".to_string()),
            },
        },
        None => Selection {
            index: 0,
            by_line: None,
            first_line,
            note: Some(format!(
                "no lines for {agent_id}: candidate 0 selected, unedited"
            )),
        },
    }
}

/// Whether a line was applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LineStatus {
    /// Applied.
    Accepted,
    /// Not applied; the reason says why.
    Rejected,
}

/// The outcome of one program line, as the report and `cape-plan edit --json` show it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LineReport {
    /// 1-based line number in the source.
    pub line: usize,
    /// The line as written.
    pub text: String,
    /// Accepted or rejected.
    pub status: LineStatus,
    /// Why it was rejected; `null` when accepted.
    pub reason: Option<String>,
}

impl LineReport {
    /// An accepted line.
    pub fn accepted(line: &Line) -> LineReport {
        LineReport {
            line: line.line,
            text: line.text.clone(),
            status: LineStatus::Accepted,
            reason: None,
        }
    }

    /// A rejected line.
    pub fn rejected(line: &Line, reason: impl fmt::Display) -> LineReport {
        LineReport {
            line: line.line,
            text: line.text.clone(),
            status: LineStatus::Rejected,
            reason: Some(reason.to_string()),
        }
    }
}

/// The result of [`apply`].
#[derive(Debug, Clone, PartialEq)]
pub struct Applied {
    /// The candidate in use.
    pub selected: usize,
    /// Entry `k` is the pose after `k` execution steps.
    pub timeline: Vec<Pose>,
    /// One report per program line, in source order.
    pub lines: Vec<LineReport>,
    /// Remarks, e.g. that candidate 0 was selected by default.
    pub notes: Vec<String>,
}

/// Applies `program` to the candidate paths for `agent_id`, with no safety check (§5 exactly;
/// the verifier adds the checks). `max_step` is the longest move of one step, map units.
pub fn apply(candidates: &[Path], program: &Program, agent_id: &str, max_step: f64) -> Applied {
    apply_with_limits(candidates, program, agent_id, max_step, &Limits::default())
}

/// [`apply`] with explicit limits (for the timeline length cap).
pub fn apply_with_limits(
    candidates: &[Path],
    program: &Program,
    agent_id: &str,
    max_step: f64,
    limits: &Limits,
) -> Applied {
    let selection = resolve_selection(candidates.len(), program, agent_id);
    let mut notes: Vec<String> = selection.note.iter().cloned().collect();
    if candidates.is_empty() {
        notes.push("no candidate paths: nothing to edit".to_string());
    }
    let base: &[Pose] = candidates
        .get(selection.index)
        .map(Vec::as_slice)
        .unwrap_or(&[]);
    let mut edits = EditSet::new(base, max_step, limits);
    let mut lines = Vec::with_capacity(program.lines.len());
    for (i, line) in program.lines.iter().enumerate() {
        let result = selection
            .judge(i, line, agent_id, candidates.len())
            .and_then(|j| match j {
                Judged::Selects => Ok(None),
                Judged::Edit(op) => edits.with(op).map(Some),
            });
        match result {
            Ok(next) => {
                if let Some(next) = next {
                    edits = next;
                }
                lines.push(LineReport::accepted(line));
            }
            Err(e) => lines.push(LineReport::rejected(line, e)),
        }
    }
    Applied {
        selected: selection.index,
        timeline: edits.timeline(),
        lines,
        notes,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse1(s: &str) -> Result<(String, Op), ParseError> {
        let p = parse(s, Limits::default());
        match (p.program.lines.first(), p.rejections.first()) {
            (Some(l), None) => Ok((l.agent.clone(), l.op)),
            (None, Some(r)) => Err(r.reason.clone()),
            other => panic!("expected one line, got {other:?}"),
        }
    }

    fn ok(s: &str) -> Op {
        match parse1(s) {
            Ok((agent, op)) => {
                assert_eq!(agent, "car_1", "{s}");
                op
            }
            Err(e) => panic!("{s}: {e}"),
        }
    }

    fn err(s: &str) -> ParseError {
        match parse1(s) {
            Ok(x) => panic!("{s}: accepted as {x:?}"),
            Err(e) => e,
        }
    }

    #[test]
    fn parses_every_operation() {
        assert_eq!(ok("select_path(1, \"car_1\")"), Op::SelectPath { index: 1 });
        assert_eq!(
            ok("modify_translation(3, 50, -20.5, 'car_1')"),
            Op::ModifyTranslation {
                step: 3,
                dx: 50.0,
                dy: -20.5
            }
        );
        assert_eq!(
            ok("modify_rotation(2, -15, car_1)"),
            Op::ModifyRotation {
                step: 2,
                dtheta: -15.0
            }
        );
        assert_eq!(ok("wait(0, 3, \"car_1\")"), Op::Wait { step: 0, t: 3 });
        assert_eq!(
            ok("insert_waypoint(4, 1200, 850, \"car_1\")"),
            Op::InsertWaypoint {
                step: 4,
                x: 1200.0,
                y: 850.0,
                theta: None
            }
        );
        assert_eq!(
            ok("insert_waypoint(4, 1200, 850, 90, \"car_1\")"),
            Op::InsertWaypoint {
                step: 4,
                x: 1200.0,
                y: 850.0,
                theta: Some(90.0)
            }
        );
    }

    #[test]
    fn tolerates_what_models_write() {
        assert_eq!(
            ok("  wait(step=3, t=2, agent=\"car_1\");  # let car_2 pass"),
            Op::Wait { step: 3, t: 2 }
        );
        assert_eq!(
            ok("wait(agent='car_1', t=2, step=3);;"),
            Op::Wait { step: 3, t: 2 }
        );
        assert_eq!(
            ok("select_path(path_index=2, agent=car_1)"),
            Op::SelectPath { index: 2 }
        );
        assert_eq!(
            ok("modify_translation(+1, 1e2, -2.5, \"car_1\")"),
            Op::ModifyTranslation {
                step: 1,
                dx: 100.0,
                dy: -2.5
            }
        );
        assert_eq!(ok("wait(3.0, 2., \"car_1\")"), Op::Wait { step: 3, t: 2 });
        assert_eq!(
            ok("insert_waypoint(1, 10, 20, \"car_1\", theta=45)"),
            Op::InsertWaypoint {
                step: 1,
                x: 10.0,
                y: 20.0,
                theta: Some(45.0)
            }
        );
        assert_eq!(
            ok("insert_waypoint(1, 10, 20, None, \"car_1\")"),
            Op::InsertWaypoint {
                step: 1,
                x: 10.0,
                y: 20.0,
                theta: None
            }
        );
        assert_eq!(
            ok("modify_rotation(2, d_theta=.5, agent='car_1',)"),
            Op::ModifyRotation {
                step: 2,
                dtheta: 0.5
            }
        );
        assert_eq!(ok("`wait(1, 1, \"car_1\")`"), Op::Wait { step: 1, t: 1 });
        assert_eq!(ok("wait (1, 1, \"car_1\")"), Op::Wait { step: 1, t: 1 });
    }

    #[test]
    fn skips_fences_comments_and_blank_lines() {
        let text = "Here is the program:\n```python\n# plan\n\nselect_path(0, \"car_1\")\nwait(1, 2, \"car_1\") # ok\n```\n";
        let p = parse(text, Limits::default());
        assert_eq!(p.program.lines.len(), 2);
        assert_eq!(p.program.lines[0].line, 5);
        assert_eq!(p.program.lines[1].line, 6);
        assert_eq!(p.program.lines[1].text, "wait(1, 2, \"car_1\") # ok");
        assert_eq!(p.rejections.len(), 1);
        assert_eq!(p.rejections[0].line, 1);
        assert_eq!(p.rejections[0].reason, ParseError::NotACall);
    }

    #[test]
    fn hash_inside_quotes_is_not_a_comment() {
        assert_eq!(
            strip_comment("wait(1, 2, \"a#b\") # c"),
            "wait(1, 2, \"a#b\") "
        );
        assert!(matches!(
            err("wait(1, 2, \"a#b\")"),
            ParseError::BadAgentName(..)
        ));
    }

    #[test]
    fn rejects_with_precise_reasons() {
        use ParseError::*;
        assert_eq!(
            err("teleport(1, \"car_1\")"),
            UnknownOperation("teleport".into())
        );
        assert_eq!(err("I will wait for car_2."), NotACall);
        assert_eq!(err("x = 3"), NotACall);
        assert_eq!(err("wait(1, 2, \"car_1\""), Unclosed);
        assert_eq!(err("wait(1, 2, \"car_1)"), UnterminatedString);
        assert_eq!(
            err("wait(1, 2, \"car_1\"); wait(2, 1, \"car_1\")"),
            TrailingText("; wait(2, 1, \"car_1\")".into())
        );
        assert_eq!(err("wait(1, , \"car_1\")"), EmptyArgument);
        assert_eq!(err("wait(1, 2*3, \"car_1\")"), BadArgument("2*3".into()));
        assert_eq!(err("wait(1, max(2, 3), \"car_1\")"), Nested);
        assert_eq!(err("wait(step=1, 2, \"car_1\")"), PositionalAfterKeyword);
        assert!(matches!(
            err("wait(1, 2, speed=3, agent=\"car_1\")"),
            UnknownArgument { op: "wait", .. }
        ));
        assert_eq!(
            err("wait(1, 2, step=3, agent=\"car_1\")"),
            DuplicateArgument("step")
        );
        assert_eq!(
            err("wait(1, 2, \"car_1\", agent=\"car_1\")"),
            DuplicateArgument("agent")
        );
        assert_eq!(err("wait(1, \"car_1\")"), MissingArgument("t"));
        assert_eq!(err("wait(1, 2)"), MissingArgument("agent"));
        assert_eq!(err("select_path()"), MissingArgument("path_index"));
        assert!(matches!(
            err("wait(1, 2, 3, \"car_1\")"),
            WrongArity {
                op: "wait",
                got: 4,
                ..
            }
        ));
        assert!(matches!(
            err("insert_waypoint(1, 2, 3, 4, 5, \"car_1\")"),
            WrongArity { got: 6, .. }
        ));
        assert_eq!(
            err("wait(\"car_1\", 1, 2)"),
            NotANumber {
                param: "step",
                got: "\"car_1\"".into()
            }
        );
        assert_eq!(err("wait(1, 2, 7)"), AgentNotAName("7".into()));
        assert!(matches!(err("wait(1, 2, \"\")"), BadAgentName(..)));
        assert!(matches!(err("wait(1, 2, \"car 1\")"), BadAgentName(..)));
        assert!(matches!(
            err(&format!("wait(1, 2, \"{}\")", "a".repeat(65))),
            BadAgentName(..)
        ));
        assert_eq!(
            err("modify_translation(1, nan, 0, \"car_1\")"),
            NonFinite {
                param: "dx",
                got: "nan".into()
            }
        );
        assert_eq!(
            err("modify_translation(1, 0, -inf, \"car_1\")"),
            NonFinite {
                param: "dy",
                got: "-inf".into()
            }
        );
        assert_eq!(
            err("modify_translation(1, 1e400, 0, \"car_1\")"),
            NonFinite {
                param: "dx",
                got: "1e400".into()
            }
        );
        assert_eq!(
            err("wait(2.5, 1, \"car_1\")"),
            NotInteger {
                param: "step",
                got: 2.5
            }
        );
        assert_eq!(
            err("wait(2, 0.5, \"car_1\")"),
            NotInteger {
                param: "t",
                got: 0.5
            }
        );
        assert_eq!(
            err("wait(-1, 1, \"car_1\")"),
            Negative {
                param: "step",
                got: -1.0
            }
        );
        assert_eq!(
            err("wait(1, -3, \"car_1\")"),
            Negative {
                param: "t",
                got: -3.0
            }
        );
        assert_eq!(
            err("wait(1, 500, \"car_1\")"),
            OutOfBounds {
                param: "t",
                got: 500.0,
                limit: 100.0
            }
        );
        assert_eq!(
            err("select_path(1e9, \"car_1\")"),
            OutOfBounds {
                param: "path_index",
                got: 1e9,
                limit: 10000.0
            }
        );
        assert_eq!(
            err("modify_translation(1, 2e6, 0, \"car_1\")"),
            OutOfBounds {
                param: "dx",
                got: 2e6,
                limit: 1e6
            }
        );
        assert_eq!(
            err("modify_rotation(1, 1000, \"car_1\")"),
            OutOfBounds {
                param: "dtheta",
                got: 1000.0,
                limit: 720.0
            }
        );
        assert_eq!(
            err("insert_waypoint(1, 0, 0, 1e5, \"car_1\")"),
            OutOfBounds {
                param: "theta",
                got: 1e5,
                limit: 720.0
            }
        );
        assert_eq!(err("wait(0x10, 1, \"car_1\")"), BadArgument("0x10".into()));
        assert_eq!(
            err("wait(step, 1, \"car_1\")"),
            NotANumber {
                param: "step",
                got: "step".into()
            }
        );
        assert_eq!(err("wait(1, 2, ==3)"), BadArgument("==3".into()));
    }

    #[test]
    fn caps_line_length_and_count() {
        let long = format!("wait(1, 2, \"car_1\"){}", " ".repeat(300) + ";");
        // Trailing whitespace and semicolons are not counted.
        assert!(parse(&long, Limits::default()).rejections.is_empty());
        let long = format!("modify_translation(1, {}, 0, \"car_1\")", "1".repeat(300));
        let p = parse(&long, Limits::default());
        assert!(matches!(
            p.rejections[0].reason,
            ParseError::TooLong { limit: 256, .. }
        ));
        assert!(p.rejections[0].text.ends_with('…'));
        // A long trailing comment does not count.
        let commented = format!("wait(1, 2, \"car_1\") # {}", "x".repeat(400));
        assert_eq!(parse(&commented, Limits::default()).program.lines.len(), 1);

        let limits = Limits {
            max_lines: 3,
            ..Limits::default()
        };
        let text = "wait(1, 1, \"car_1\")\n".repeat(20);
        let p = parse(&text, limits);
        assert_eq!(p.program.lines.len(), 3);
        // Three more reported one by one, then one summary for the other fourteen.
        assert_eq!(p.rejections.len(), 4);
        assert_eq!(
            p.rejections[0].reason,
            ParseError::TooManyLines { limit: 3 }
        );
        assert_eq!(p.rejections[0].line, 4);
        assert_eq!(
            p.rejections[3].reason,
            ParseError::ManyMoreLines { limit: 3, more: 13 }
        );
        assert_eq!(p.rejections[3].line, 7);
    }

    #[test]
    fn prints_canonically() {
        let p = Program::from_ops([
            ("car_1", Op::SelectPath { index: 1 }),
            (
                "car_1",
                Op::ModifyTranslation {
                    step: 3,
                    dx: 0.1 + 0.2,
                    dy: -20.0,
                },
            ),
            (
                "car_1",
                Op::InsertWaypoint {
                    step: 2,
                    x: 5e-300,
                    y: 1e6,
                    theta: Some(-90.0),
                },
            ),
        ]);
        let text = p.to_string();
        assert_eq!(
            text,
            "select_path(1, \"car_1\")\nmodify_translation(3, 0.30000000000000004, -20, \"car_1\")\ninsert_waypoint(2, 5e-300, 1000000, -90, \"car_1\")\n"
        );
        let back = parse(&text, Limits::default());
        assert!(back.rejections.is_empty());
        assert_eq!(back.program, p);
    }

    // ----- apply -----

    fn straight(n: usize) -> Path {
        (0..=n)
            .map(|i| Pose::new(100.0 * i as f64, 0.0, 0.0))
            .collect()
    }

    fn run(cands: &[Path], text: &str) -> Applied {
        let p = parse(text, Limits::default());
        assert!(p.rejections.is_empty(), "{:?}", p.rejections);
        apply(cands, &p.program, "car_1", 150.0)
    }

    fn reasons(a: &Applied) -> Vec<Option<String>> {
        a.lines.iter().map(|l| l.reason.clone()).collect()
    }

    #[test]
    fn select_defaults_and_rejections() {
        let cands = vec![straight(3), straight(5)];
        let a = run(&cands, "select_path(1, \"car_1\")");
        assert_eq!(a.selected, 1);
        assert_eq!(a.timeline, cands[1]);
        assert!(a.notes.is_empty());

        let a = run(&cands, "wait(1, 1, \"car_1\")");
        assert_eq!(a.selected, 0);
        assert!(a.notes[0].contains("candidate 0"), "{:?}", a.notes);

        let a = run(
            &cands,
            "select_path(7, \"car_1\")\nselect_path(1, \"car_1\")",
        );
        assert_eq!(a.selected, 0);
        let r = reasons(&a);
        assert!(r[0].as_deref().is_some_and(|s| s.contains("out of range")));
        assert!(r[1]
            .as_deref()
            .is_some_and(|s| s.contains("must be the first line")));

        // Another agent's lines are rejected and do not count as "first".
        let a = run(
            &cands,
            "select_path(0, \"car_2\")\nselect_path(1, \"car_1\")\nwait(1, 1, car_2)",
        );
        assert_eq!(a.selected, 1);
        let r = reasons(&a);
        assert!(r[0].as_deref().is_some_and(|s| s.contains("car_2")));
        assert_eq!(r[1], None);
        assert!(r[2].as_deref().is_some_and(|s| s.contains("agent `car_2`")));
    }

    #[test]
    fn no_candidates_never_panics() {
        let a = run(&[], "select_path(0, \"car_1\")\nwait(0, 2, \"car_1\")");
        assert!(a.timeline.is_empty());
        assert!(a.lines.iter().all(|l| l.status == LineStatus::Rejected));
    }

    #[test]
    fn translation_keeps_theta_and_subdivides() {
        let cands = vec![straight(3)];
        let a = run(&cands, "modify_translation(2, 0, 200, \"car_1\")");
        // 0 → 100 → (200, 200) → 300: the moved segments are 223.6 long, split in two each.
        assert_eq!(a.timeline.len(), 6);
        assert_eq!(a.timeline[3], Pose::new(200.0, 200.0, 0.0));
        for w in a.timeline.windows(2) {
            assert!(w[0].distance(&w[1]) <= 150.0 + 1e-9);
        }
        assert_eq!(a.timeline.last(), cands[0].last());
    }

    #[test]
    fn rotation_and_endpoint_rules() {
        let cands = vec![straight(3)];
        let a = run(&cands, "modify_rotation(1, 200, \"car_1\")");
        assert_eq!(a.timeline[1].theta, -160.0);
        let a = run(
            &cands,
            "modify_rotation(0, 10, \"car_1\")\nmodify_translation(3, 1, 1, \"car_1\")\ninsert_waypoint(3, 400, 0, \"car_1\")\nwait(9, 1, \"car_1\")",
        );
        let r = reasons(&a);
        assert_eq!(r[0], Some(EditError::MovesStart.to_string()));
        assert_eq!(r[1], Some(EditError::MovesGoal(3).to_string()));
        assert_eq!(r[2], Some(EditError::InsertAfterGoal(3).to_string()));
        assert_eq!(
            r[3],
            Some(EditError::StepOutOfRange { step: 9, last: 3 }.to_string())
        );
        assert_eq!(a.timeline, cands[0]);
    }

    #[test]
    fn waits_at_start_and_goal() {
        let cands = vec![straight(2)];
        let a = run(
            &cands,
            "wait(0, 2, \"car_1\")\nwait(2, 1, \"car_1\")\nwait(1, 0, \"car_1\")",
        );
        let p = &cands[0];
        assert_eq!(a.timeline, vec![p[0], p[0], p[0], p[1], p[2], p[2]]);
    }

    #[test]
    fn inserts_are_anchored_to_original_steps() {
        let cands = vec![straight(3)];
        let a = run(
            &cands,
            "insert_waypoint(1, 100, 100, \"car_1\")\ninsert_waypoint(1, 200, 100, 45, \"car_1\")\nwait(2, 1, \"car_1\")\nmodify_translation(2, 0, 50, \"car_1\")",
        );
        let t = &a.timeline;
        assert_eq!(t[1], Pose::new(100.0, 0.0, 0.0));
        // Faces the direction of travel into it: straight down.
        assert_eq!(t[2], Pose::new(100.0, 100.0, 90.0));
        assert_eq!(t[3], Pose::new(200.0, 100.0, 45.0));
        // Original waypoint 2, moved, and its wait: the later lines still say "2".
        assert_eq!(t[4], Pose::new(200.0, 50.0, 0.0));
        assert_eq!(t[5], t[4]);
        assert_eq!(t.last(), cands[0].last());
    }

    #[test]
    fn single_waypoint_path() {
        let cands = vec![vec![Pose::new(5.0, 5.0, 0.0)]];
        let a = run(
            &cands,
            "wait(0, 2, \"car_1\")\nmodify_translation(0, 1, 1, \"car_1\")\ninsert_waypoint(0, 1, 1, \"car_1\")",
        );
        assert_eq!(a.timeline.len(), 3);
        let r = reasons(&a);
        assert_eq!(r[0], None);
        assert_eq!(r[1], Some(EditError::MovesStart.to_string()));
        assert_eq!(r[2], Some(EditError::InsertAfterGoal(0).to_string()));
    }

    #[test]
    fn timeline_cap() {
        let cands = vec![straight(2)];
        let text = "wait(1, 100, \"car_1\")\n".repeat(30);
        let a = run(&cands, &text);
        assert!(a.timeline.len() <= Limits::default().max_timeline_steps + 1);
        assert!(a.lines.iter().any(|l| l
            .reason
            .as_deref()
            .is_some_and(|r| r.contains("more than the limit"))));
        let far = run(&cands, "insert_waypoint(0, 1000000, 1000000, \"car_1\")");
        assert!(far.lines[0]
            .reason
            .as_deref()
            .is_some_and(|r| r.contains("steps")));
    }
}

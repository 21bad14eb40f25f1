//! Controlled English for utterances: writing them, and reading cues back out of any text.
//!
//! An offline utterance says three things, each in a fixed form the parser reads back
//! exactly (and that an LLM peer or a person reads naturally):
//! - where I am heading: the destination kind and name ("the exit", "charging spot B",
//!   "parking spot 3") and its relative direction from where I am, in the map frame as seen
//!   on the top-down map ("on the upper left": −x and −y, since +y is down);
//! - a coordination proposal: "I will go first, please wait.", "I will wait for you to
//!   pass.", "I will back out and let you pass.";
//! - optionally a lateral intent: "I will keep to my right."
//!
//! [`parse_utterance`] reads the same cues from *any* text, case-insensitively and
//! tolerantly: destination words (exit, charging, parking, spot names), direction words
//! (upper/lower/left/right/top/bottom/north/south/east/west), and the speaker's intent
//! (yield or wait, go first, back out, stay, keep left or right), telling "I will wait" from
//! "please wait" by who the subject is. Input is capped at [`MAX_PARSE_CHARS`] characters.
//!
//! Invariants: deterministic, no I/O, total (no input panics).

use cape_planner::geom::Pose;
use cape_planner::map::{Map, Place, PlaceKind};
use serde::{Deserialize, Serialize};

/// The most characters of an utterance that are read; the rest is ignored.
pub const MAX_PARSE_CHARS: usize = 4000;

/// The most tokens of an utterance that are read.
const MAX_TOKENS: usize = 800;

/// What a speaker says it will do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Intent {
    /// It will wait for the others to pass.
    Yield,
    /// It will go first and asks the others to wait.
    GoFirst,
    /// It will back out of the way (a stronger yield).
    BackOut,
    /// It is not going anywhere.
    Stay,
}

impl Intent {
    /// True for the intents that leave the way to the others (yield, back out, stay).
    pub fn yields(&self) -> bool {
        !matches!(self, Intent::GoFirst)
    }
}

/// A side, as the driver sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    /// The driver's left.
    Left,
    /// The driver's right.
    Right,
}

impl Side {
    /// The unit vector to this side of a vehicle heading `theta_deg`, map frame (+y down):
    /// facing +x, left is −y (up the screen).
    pub fn vector(&self, theta_deg: f64) -> [f64; 2] {
        let (s, c) = theta_deg.to_radians().sin_cos();
        match self {
            Side::Left => [s, -c],
            Side::Right => [-s, c],
        }
    }

    /// `"left"` or `"right"`.
    pub fn word(&self) -> &'static str {
        match self {
            Side::Left => "left",
            Side::Right => "right",
        }
    }
}

/// Cues read from one utterance.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct UtteranceCues {
    /// Destination kinds mentioned (exit, charging, parking), in order of first mention.
    pub kinds: Vec<PlaceKind>,
    /// Place names given as a destination ("spot 3" gives `3`), lower case, in order.
    pub places: Vec<String>,
    /// Place names given as where the speaker comes from ("leaving spot 3"), lower case.
    pub origins: Vec<String>,
    /// The destination's direction as a unit vector in the map frame (+y down), if any
    /// direction words were used.
    pub direction: Option<[f64; 2]>,
    /// What the speaker says it will do.
    pub intent: Option<Intent>,
    /// The side the speaker says it will keep to.
    pub lateral: Option<Side>,
    /// Where the speaker says its destination lies from where it stands, in metres in the
    /// map frame (+x right, +y down): the sum of every "N m to the right / left / up / down"
    /// it said ("a point 40 m to the right and 3.5 m down" gives `[40, 3.5]`). This is how
    /// a destination that is no place of the map is told.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset_m: Option<[f64; 2]>,
}

impl UtteranceCues {
    /// True when the cues name `place` as a destination (case-insensitive).
    pub fn names_place(&self, place: &str) -> bool {
        let p = place.to_lowercase();
        self.places.contains(&p)
    }

    /// True when nothing was understood.
    pub fn is_empty(&self) -> bool {
        *self == UtteranceCues::default()
    }
}

/// The direction phrase for a displacement `(dx, dy)` in the map frame (+y down): one of
/// eight ("on the upper left", "on the right", …), `None` for a displacement shorter than
/// `min_len` or not finite.
pub fn direction_phrase(dx: f64, dy: f64, min_len: f64) -> Option<&'static str> {
    let len = dx.hypot(dy);
    if !len.is_finite() || len < min_len.max(1e-9) {
        return None;
    }
    // Angle in screen terms: 0 = right, +90 = down.
    let a = dy.atan2(dx).to_degrees();
    let sector = (((a + 360.0 + 22.5) % 360.0) / 45.0) as usize;
    Some(match sector {
        0 => "on the right",
        1 => "on the lower right",
        2 => "below",
        3 => "on the lower left",
        4 => "on the left",
        5 => "on the upper left",
        6 => "above",
        _ => "on the upper right",
    })
}

/// The phrase for a destination `(dx, dy)` metres away in the map frame (+y down), to a
/// tenth of a metre, as [`parse_offset`] reads it back: "40 m to the right", "12.5 m to the
/// left and 3 m down". `None` when both components round to zero or are not finite.
pub fn offset_phrase(dx_m: f64, dy_m: f64) -> Option<String> {
    let tenths = |v: f64| {
        let t = (v * 10.0).round();
        (t.is_finite() && t.abs() <= 10.0 * MAX_OFFSET_M).then_some(t)
    };
    let (tx, ty) = (tenths(dx_m)?, tenths(dy_m)?);
    let metres = |t: f64| {
        let v = t.abs() / 10.0;
        if t % 10.0 == 0.0 {
            format!("{v:.0} m")
        } else {
            format!("{v:.1} m")
        }
    };
    let mut parts = vec![];
    if tx != 0.0 {
        let side = if tx > 0.0 { "right" } else { "left" };
        parts.push(format!("{} to the {side}", metres(tx)));
    }
    if ty != 0.0 {
        let way = if ty > 0.0 { "down" } else { "up" };
        parts.push(format!("{} {way}", metres(ty)));
    }
    (!parts.is_empty()).then(|| parts.join(" and "))
}

/// [`offset_phrase`] for where `to` lies from `from` on `map` (map units turned to metres).
pub fn offset_phrase_between(map: &Map, from: &Pose, to: &Pose) -> Option<String> {
    let upm = map.metre();
    offset_phrase((to.x - from.x) / upm, (to.y - from.y) / upm)
}

/// The largest offset component [`parse_offset`] accepts, metres; larger numbers are not
/// distances on any lot.
const MAX_OFFSET_M: f64 = 100_000.0;

/// Reads a destination's offset from the speaker out of any text: every "N m (to the)
/// right / left / up / down" (also metres, meters, east, west, north, south, above, below,
/// "40m"), summed, in metres in the map frame (+y down). `None` when there is none. Reads
/// the first [`MAX_PARSE_CHARS`] characters.
pub fn parse_offset(text: &str) -> Option<[f64; 2]> {
    #[derive(PartialEq)]
    enum Tok {
        Num(f64),
        Word(String),
        Stop,
    }
    let chars: Vec<char> = text.chars().take(MAX_PARSE_CHARS).collect();
    let mut toks = vec![];
    let mut i = 0;
    while i < chars.len() && toks.len() < MAX_TOKENS {
        let c = chars[i];
        if c.is_ascii_digit() {
            let start = i;
            while i < chars.len() && chars[i].is_ascii_digit() {
                i += 1;
            }
            if i + 1 < chars.len() && chars[i] == '.' && chars[i + 1].is_ascii_digit() {
                i += 1;
                while i < chars.len() && chars[i].is_ascii_digit() {
                    i += 1;
                }
            }
            let n: String = chars[start..i].iter().collect();
            toks.push(n.parse().map_or(Tok::Stop, Tok::Num));
        } else if c.is_alphabetic() {
            let start = i;
            while i < chars.len() && chars[i].is_alphabetic() {
                i += 1;
            }
            let w: String = chars[start..i].iter().collect();
            toks.push(Tok::Word(w.to_lowercase()));
        } else {
            if !c.is_whitespace() && c != '-' {
                toks.push(Tok::Stop);
            }
            i += 1;
        }
    }
    let word = |k: usize| match toks.get(k) {
        Some(Tok::Word(w)) => w.as_str(),
        _ => "",
    };
    let (mut x, mut y, mut found) = (0.0_f64, 0.0_f64, false);
    for (k, t) in toks.iter().enumerate() {
        let Tok::Num(n) = t else { continue };
        let metres = matches!(word(k + 1), "m" | "metre" | "metres" | "meter" | "meters");
        if !(metres && n.is_finite() && *n <= MAX_OFFSET_M) {
            continue;
        }
        let mut j = k + 2;
        while matches!(
            word(j),
            "to" | "towards" | "toward" | "the" | "further" | "farther"
        ) && j < k + 5
        {
            j += 1;
        }
        let (ux, uy) = match word(j) {
            "right" | "east" | "rightwards" => (1.0, 0.0),
            "left" | "west" | "leftwards" => (-1.0, 0.0),
            "down" | "below" | "south" | "downwards" => (0.0, 1.0),
            "up" | "above" | "north" | "upwards" => (0.0, -1.0),
            _ => continue,
        };
        x += ux * n;
        y += uy * n;
        found = true;
    }
    found.then_some([x, y])
}

/// How a destination is named in an utterance: "the exit", "charging spot B",
/// "parking spot 3". With `name_spot` false, spots are only named by kind ("a charging
/// spot", "a parking spot"), as in the paper's setting where speakers give no numbers.
pub fn destination_phrase(place: &Place, name_spot: bool) -> String {
    match (place.kind, name_spot) {
        (PlaceKind::Exit, _) => "the exit".to_string(),
        (PlaceKind::Charging, true) => format!("charging spot {}", place.name),
        (PlaceKind::Charging, false) => "a charging spot".to_string(),
        (PlaceKind::Parking, true) => format!("parking spot {}", place.name),
        (PlaceKind::Parking, false) => "a parking spot".to_string(),
    }
}

/// What an offline utterance proposes.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum Proposal {
    /// "I will go first, please wait."
    GoFirst,
    /// "I will wait for … to pass." (the names of those I wait for; empty: "you").
    Yield(Vec<String>),
    /// "I will back out and let you pass."
    BackOut,
    /// Nobody is in my way: no proposal.
    CarryOn,
}

/// Writes an offline utterance.
///
/// `goal` is my destination place (`None`: I stay where I am), `from` my pose; `lateral`
/// an optional side I will keep to. Example:
/// `"Heading to the exit on the right. I will go first, please wait. I will keep to my right."`
pub fn compose_utterance(
    goal: Option<&Place>,
    from: &Pose,
    proposal: &Proposal,
    lateral: Option<Side>,
    name_spot: bool,
) -> String {
    let mut out = String::new();
    match goal {
        Some(place) => {
            out.push_str("Heading to ");
            out.push_str(&destination_phrase(place, name_spot));
            let d = place.pose;
            if let Some(dir) = direction_phrase(d.x - from.x, d.y - from.y, 100.0) {
                out.push(' ');
                out.push_str(dir);
            }
            out.push('.');
        }
        None => out.push_str("Staying where I am."),
    }
    out.push(' ');
    out.push_str(&match proposal {
        Proposal::GoFirst => "I will go first, please wait.".to_string(),
        Proposal::Yield(names) if names.is_empty() => "I will wait for you to pass.".to_string(),
        Proposal::Yield(names) => format!("I will wait for {} to pass.", join_names(names)),
        Proposal::BackOut => "I will back out and let you pass.".to_string(),
        Proposal::CarryOn => "Nobody seems to be in my way, carrying on.".to_string(),
    });
    if let Some(side) = lateral {
        out.push_str(" I will keep to my ");
        out.push_str(side.word());
        out.push('.');
    }
    out
}

/// `a`, `a and b`, `a, b and c`.
pub(crate) fn join_names(names: &[String]) -> String {
    match names {
        [] => String::new(),
        [one] => one.clone(),
        [init @ .., last] => format!("{} and {}", init.join(", "), last),
    }
}

/// Splits text into clauses of lower-case tokens. Contractions are expanded ("i'll" →
/// "i will", "don't" → "do not"); punctuation and the words "and", "then", "but", "so",
/// "while" end a clause. Identifiers keep their underscores (`car_2`).
pub(crate) fn clauses(text: &str) -> Vec<Vec<String>> {
    let mut out: Vec<Vec<String>> = vec![];
    let mut clause: Vec<String> = vec![];
    let mut word = String::new();
    let mut count = 0usize;
    let flush_word = |word: &mut String, clause: &mut Vec<String>, count: &mut usize| {
        if word.is_empty() {
            return;
        }
        let w = std::mem::take(word);
        let w = w.trim_matches('\'').to_string();
        for t in expand(&w) {
            if *count < MAX_TOKENS {
                clause.push(t);
                *count += 1;
            }
        }
    };
    for ch in text.chars().take(MAX_PARSE_CHARS) {
        let ch = if ch == '\u{2019}' || ch == '`' {
            '\''
        } else {
            ch
        };
        if ch.is_alphanumeric() || ch == '_' || ch == '\'' {
            for l in ch.to_lowercase() {
                word.push(l);
            }
        } else {
            flush_word(&mut word, &mut clause, &mut count);
            if matches!(ch, '.' | ',' | ';' | '!' | '?' | ':' | '\n' | '(' | ')') {
                if !clause.is_empty() {
                    out.push(std::mem::take(&mut clause));
                }
            } else if ch == '-' || ch == '/' {
                // "upper-left" reads as two words; nothing else to do.
            }
        }
        if let Some(last) = clause.last() {
            if matches!(last.as_str(), "and" | "then" | "but" | "so" | "while") {
                clause.pop();
                if !clause.is_empty() {
                    out.push(std::mem::take(&mut clause));
                }
            }
        }
    }
    flush_word(&mut word, &mut clause, &mut count);
    if let Some(last) = clause.last() {
        if matches!(last.as_str(), "and" | "then" | "but" | "so" | "while") {
            clause.pop();
        }
    }
    if !clause.is_empty() {
        out.push(clause);
    }
    out
}

/// Expands a lower-case word with an apostrophe into plain tokens.
fn expand(w: &str) -> Vec<String> {
    let table: &[(&str, &[&str])] = &[
        ("i'll", &["i", "will"]),
        ("i'm", &["i", "am"]),
        ("i've", &["i", "have"]),
        ("i'd", &["i", "would"]),
        ("you'll", &["you", "will"]),
        ("you're", &["you", "are"]),
        ("we'll", &["we", "will"]),
        ("let's", &["let", "us"]),
        ("won't", &["will", "not"]),
        ("can't", &["can", "not"]),
        ("cannot", &["can", "not"]),
        ("dont", &["do", "not"]),
        ("wont", &["will", "not"]),
        ("im", &["i", "am"]),
        ("ill", &["i", "will"]),
    ];
    for (k, v) in table {
        if w == *k {
            return v.iter().map(|s| s.to_string()).collect();
        }
    }
    if let Some(stem) = w.strip_suffix("n't") {
        return vec![stem.to_string(), "not".to_string()];
    }
    if let Some(stem) = w.strip_suffix("'s") {
        return vec![stem.to_string()];
    }
    if let Some(stem) = w.strip_suffix("'ll") {
        return vec![stem.to_string(), "will".to_string()];
    }
    vec![w.replace('\'', "")]
}

/// Who a verb in a clause is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Actor {
    /// The speaker.
    Me,
    /// The one addressed (or a third party).
    Other,
}

/// The kinds of verb the intent parser knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Verb {
    Wait,
    Go,
    Back,
    Stay,
}

/// A verb found in a clause: what, where (token index), and how many tokens it spans.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct VerbHit {
    pub verb: Verb,
    pub at: usize,
    pub len: usize,
    /// The actor when the phrase fixes it ("after you": I wait).
    pub forced: Option<Actor>,
}

/// Finds the intent verbs of a clause, left to right.
pub(crate) fn find_verbs(c: &[String]) -> Vec<VerbHit> {
    let mut out = vec![];
    let w = |i: usize| c.get(i).map(String::as_str).unwrap_or("");
    let mut i = 0;
    while i < c.len() {
        let (a, b) = (w(i), w(i + 1));
        let hit = match a {
            "wait" | "waits" | "waiting" | "waited" | "yield" | "yields" | "yielding" | "hold"
            | "holds" | "holding" | "pause" | "pausing" | "stop" | "stopping" => {
                Some((Verb::Wait, 1))
            }
            "give" | "giving" | "gives" if b == "way" => Some((Verb::Wait, 2)),
            "stand" | "standing" if b == "by" => Some((Verb::Wait, 2)),
            "after" if b == "you" => {
                out.push(VerbHit {
                    verb: Verb::Wait,
                    at: i,
                    len: 2,
                    forced: Some(Actor::Me),
                });
                i += 2;
                continue;
            }
            "after" if b == "me" => {
                out.push(VerbHit {
                    verb: Verb::Wait,
                    at: i,
                    len: 2,
                    forced: Some(Actor::Other),
                });
                i += 2;
                continue;
            }
            "go" | "goes" | "going" | "went" | "move" | "moving" | "drive" | "driving"
                if b == "first" || b == "ahead" || b == "through" =>
            {
                Some((Verb::Go, 2))
            }
            "pass" | "passes" | "passing" | "proceed" | "proceeds" | "proceeding" => {
                Some((Verb::Go, 1))
            }
            "coming" | "come" if b == "through" => Some((Verb::Go, 2)),
            "first" if i > 0 && matches!(w(i - 1), "me" | "you" | "i") => Some((Verb::Go, 1)),
            "back" | "backs" | "backing" | "pull" | "pulling" | "move" | "moving"
                if matches!(b, "out" | "up" | "back" | "away" | "off") =>
            {
                Some((Verb::Back, 2))
            }
            "reverse" | "reversing" | "reverses" => Some((Verb::Back, 1)),
            "staying" | "remain" | "remaining" | "parked" => Some((Verb::Stay, 1)),
            "stay" | "stays" if matches!(b, "here" | "put" | "where" | "parked") => {
                Some((Verb::Stay, 2))
            }
            "not" if matches!(b, "moving" | "leaving" | "going") => Some((Verb::Stay, 2)),
            _ => None,
        };
        match hit {
            Some((verb, len)) => {
                out.push(VerbHit {
                    verb,
                    at: i,
                    len,
                    forced: None,
                });
                i += len;
            }
            None => i += 1,
        }
    }
    out
}

/// True for a token that can be a spot's name: one letter or digit, or up to three letters
/// and digits with at least one digit (`3`, `a`, `12`, `b2`).
fn is_place_name(n: &str) -> bool {
    let len = n.chars().count();
    (1..=3).contains(&len)
        && n.chars().all(|ch| ch.is_alphanumeric())
        && (len == 1 || n.chars().any(|ch| ch.is_ascii_digit()))
        && n != "i"
}

/// True when the verb at `at` is negated ("not", "never", "no" in the two tokens before it,
/// after the subject).
pub(crate) fn negated(c: &[String], at: usize) -> bool {
    let lo = at.saturating_sub(2);
    c[lo..at]
        .iter()
        .any(|t| matches!(t.as_str(), "not" | "never" | "no" | "without"))
}

/// Who the verb at `hit` is about: the nearest pronoun before it in the clause ("I", "me",
/// "we", "us" → me; "you", "please", another agent's name → the other); with none, the
/// object after it ("wait for me" → the other waits), else a gerund ("waiting") is about
/// me and a bare verb at the start of a clause is an imperative (about the other).
pub(crate) fn actor(c: &[String], hit: &VerbHit) -> Actor {
    if let Some(a) = hit.forced {
        return a;
    }
    for t in c[..hit.at].iter().rev() {
        match t.as_str() {
            "i" | "me" | "we" | "us" | "my" | "myself" => return Actor::Me,
            "you" | "your" | "please" | "yourself" | "they" | "he" | "she" | "others" => {
                return Actor::Other
            }
            t if looks_like_agent(t) => return Actor::Other,
            _ => {}
        }
    }
    let after = &c[(hit.at + hit.len).min(c.len())..];
    for pair in after.windows(2).take(3) {
        if pair[0] == "for" || pair[0] == "let" {
            match pair[1].as_str() {
                "me" | "us" => return Actor::Other,
                "you" => return Actor::Me,
                _ => {}
            }
        }
    }
    match c.get(hit.at) {
        Some(v) if v.ends_with("ing") || v == "parked" => Actor::Me,
        _ if hit.at == 0 => Actor::Other,
        _ => Actor::Me,
    }
}

/// True for tokens that look like an agent id (`car_2`, `robot7`): letters and digits with
/// an underscore or a trailing digit, and not just a number.
pub(crate) fn looks_like_agent(t: &str) -> bool {
    t.len() >= 3
        && t.chars().any(|c| c.is_ascii_alphabetic())
        && (t.contains('_') || t.chars().last().is_some_and(|c| c.is_ascii_digit()))
}

/// Reads the cues of one utterance. Never fails: text it does not understand gives empty
/// cues. Case-insensitive; contractions, punctuation and hyphens are tolerated.
///
/// ```
/// use cape_negotiation::offline::utterance::{parse_utterance, Intent};
/// use cape_planner::map::PlaceKind;
/// let c = parse_utterance("Heading for the EXIT, lower right -- I'll wait for you to pass.");
/// assert_eq!(c.kinds, vec![PlaceKind::Exit]);
/// assert_eq!(c.intent, Some(Intent::Yield));
/// let d = c.direction.unwrap_or_default();
/// assert!(d[0] > 0.0 && d[1] > 0.0); // right is +x, lower is +y
/// ```
pub fn parse_utterance(text: &str) -> UtteranceCues {
    let mut cues = UtteranceCues::default();
    let (mut dx, mut dy) = (0.0_f64, 0.0_f64);
    let mut dir_words = 0usize;
    // Intent votes in order: the last decisive clause wins ties.
    let mut votes: Vec<Intent> = vec![];
    for c in clauses(text) {
        let mut consumed = vec![false; c.len()];
        let w = |i: usize| c.get(i).map(String::as_str).unwrap_or("");
        // Lateral intent: keep/stay/hug/pass/drive on/to (my/your/the) left/right.
        for i in 0..c.len() {
            if !matches!(
                w(i),
                "keep"
                    | "keeping"
                    | "stay"
                    | "staying"
                    | "hug"
                    | "hugging"
                    | "pass"
                    | "passing"
                    | "drive"
                    | "driving"
                    | "turn"
                    | "turning"
                    | "veer"
                    | "move"
                    | "moving"
                    | "steer"
                    | "steering"
                    | "pull"
                    | "pulling"
            ) {
                continue;
            }
            let mut j = i + 1;
            let mut whose = None;
            while j < c.len() && j <= i + 4 {
                match w(j) {
                    "to" | "on" | "the" | "over" | "a" | "bit" | "little" | "towards"
                    | "toward" | "hard" | "far" => {}
                    "my" => whose = Some(Actor::Me),
                    "your" => whose = Some(Actor::Other),
                    "left" | "right" => {
                        let side = if w(j) == "left" {
                            Side::Left
                        } else {
                            Side::Right
                        };
                        for k in consumed.iter_mut().take(j + 1).skip(i) {
                            *k = true;
                        }
                        let hit = VerbHit {
                            verb: Verb::Go,
                            at: i,
                            len: 1,
                            forced: None,
                        };
                        let who = whose.unwrap_or_else(|| actor(&c, &hit));
                        let is_turn = matches!(w(i), "turn" | "turning");
                        if who == Actor::Me && !is_turn && !negated(&c, i) {
                            cues.lateral = Some(side);
                        }
                        break;
                    }
                    _ => break,
                }
                j += 1;
            }
        }
        // Destinations and origins.
        let origin_ctx = |i: usize| {
            let lo = i.saturating_sub(3);
            c[lo..i].iter().any(|t| {
                matches!(
                    t.as_str(),
                    "from" | "leaving" | "out" | "exiting" | "vacating" | "left" | "started"
                )
            })
        };
        for i in 0..c.len() {
            let t = w(i);
            let kind = match t {
                "exit" | "exits" | "exiting" => Some(PlaceKind::Exit),
                "out" if w(i.wrapping_sub(1)) == "way" => Some(PlaceKind::Exit),
                "leave" | "leaving" | "depart" | "departing"
                    if w(i + 1) == "lot"
                        || (matches!(w(i + 1), "the" | "this")
                            && matches!(w(i + 2), "lot" | "parking" | "car")) =>
                {
                    Some(PlaceKind::Exit)
                }
                t if t.starts_with("charg") || t == "battery" || t == "charger" => {
                    Some(PlaceKind::Charging)
                }
                "park" | "parking" => Some(PlaceKind::Parking),
                _ => None,
            };
            if let Some(k) = kind {
                if !origin_ctx(i) && !cues.kinds.contains(&k) {
                    cues.kinds.push(k);
                }
            }
            let spot_word = matches!(
                t,
                "spot"
                    | "spots"
                    | "space"
                    | "bay"
                    | "stall"
                    | "slot"
                    | "place"
                    | "number"
                    | "no"
                    | "station"
                    | "charger"
            );
            let mut name = None;
            if spot_word {
                let n = w(i + 1);
                if is_place_name(n) {
                    name = Some(n.to_string());
                }
            } else if let Some(rest) = t.strip_prefix("spot") {
                if is_place_name(rest) {
                    name = Some(rest.to_string());
                }
            }
            if let Some(n) = name {
                let list = if origin_ctx(i) {
                    &mut cues.origins
                } else {
                    &mut cues.places
                };
                if !list.contains(&n) {
                    list.push(n);
                }
            }
        }
        // Directions (words not used by a lateral intent).
        for (i, used) in consumed.iter().enumerate() {
            if *used {
                continue;
            }
            let (x, y) = match w(i) {
                "upper" | "top" | "north" | "northern" | "above" | "upwards" => (0.0, -1.0),
                "lower" | "bottom" | "south" | "southern" | "below" | "downwards" => (0.0, 1.0),
                "left" | "west" | "western" | "leftwards" => (-1.0, 0.0),
                "right" | "east" | "eastern" | "rightwards" => (1.0, 0.0),
                "northeast" => (1.0, -1.0),
                "northwest" => (-1.0, -1.0),
                "southeast" => (1.0, 1.0),
                "southwest" => (-1.0, 1.0),
                _ => continue,
            };
            // "left" after "I" or "just" is the verb ("I left spot 3").
            if w(i) == "left" && matches!(w(i.wrapping_sub(1)), "i" | "just" | "have") {
                continue;
            }
            // "right" as in "right now", "right away", "all right".
            if w(i) == "right"
                && (matches!(w(i + 1), "now" | "away" | "here" | "there")
                    || w(i.wrapping_sub(1)) == "all")
            {
                continue;
            }
            dx += x;
            dy += y;
            dir_words += 1;
        }
        // Intent.
        for hit in find_verbs(&c) {
            if negated(&c, hit.at) {
                continue;
            }
            let who = actor(&c, &hit);
            let intent = match (hit.verb, who) {
                (Verb::Wait, Actor::Me) => Intent::Yield,
                (Verb::Wait, Actor::Other) => Intent::GoFirst,
                (Verb::Go, Actor::Me) => Intent::GoFirst,
                (Verb::Go, Actor::Other) => Intent::Yield,
                (Verb::Back, Actor::Me) => Intent::BackOut,
                (Verb::Back, Actor::Other) => Intent::GoFirst,
                (Verb::Stay, Actor::Me) => Intent::Stay,
                (Verb::Stay, Actor::Other) => continue,
            };
            votes.push(intent);
        }
    }
    if dir_words > 0 {
        let n = dx.hypot(dy);
        if n > 1e-9 {
            cues.direction = Some([dx / n, dy / n]);
        }
    }
    cues.intent = decide_intent(&votes);
    cues.offset_m = parse_offset(text);
    cues
}

/// Combines intent votes: backing out or staying beats a plain yield; between yielding and
/// going first, the majority, and on a tie the last one said.
fn decide_intent(votes: &[Intent]) -> Option<Intent> {
    if votes.contains(&Intent::BackOut) {
        return Some(Intent::BackOut);
    }
    let go = votes.iter().filter(|v| **v == Intent::GoFirst).count();
    let yielding = votes.iter().filter(|v| **v == Intent::Yield).count();
    if votes.contains(&Intent::Stay) && go == 0 {
        return Some(Intent::Stay);
    }
    match go.cmp(&yielding) {
        std::cmp::Ordering::Greater => Some(Intent::GoFirst),
        std::cmp::Ordering::Less => Some(Intent::Yield),
        std::cmp::Ordering::Equal => votes
            .iter()
            .rev()
            .find(|v| matches!(v, Intent::GoFirst | Intent::Yield))
            .copied(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn place(name: &str, kind: PlaceKind, x: f64, y: f64) -> Place {
        Place {
            name: name.into(),
            kind,
            pose: Pose::new(x, y, 0.0),
        }
    }

    #[test]
    fn directions_follow_the_image_frame() {
        assert_eq!(
            direction_phrase(-100.0, -100.0, 1.0),
            Some("on the upper left")
        );
        assert_eq!(direction_phrase(500.0, 10.0, 1.0), Some("on the right"));
        assert_eq!(direction_phrase(0.0, 500.0, 1.0), Some("below"));
        assert_eq!(
            direction_phrase(300.0, -300.0, 1.0),
            Some("on the upper right")
        );
        assert_eq!(direction_phrase(f64::NAN, 1.0, 1.0), None);
        assert_eq!(direction_phrase(1.0, 1.0, 10.0), None);
    }

    #[test]
    fn composed_utterances_parse_back() {
        let from = Pose::new(2000.0, 1500.0, 0.0);
        let exit = place("8", PlaceKind::Exit, 3700.0, 1500.0);
        let b = place("B", PlaceKind::Charging, 1000.0, 2700.0);
        let s3 = place("3", PlaceKind::Parking, 1400.0, 300.0);
        let t = compose_utterance(
            Some(&exit),
            &from,
            &Proposal::GoFirst,
            Some(Side::Right),
            true,
        );
        assert_eq!(
            t,
            "Heading to the exit on the right. I will go first, please wait. I will keep to my right."
        );
        let c = parse_utterance(&t);
        assert_eq!(c.kinds, vec![PlaceKind::Exit]);
        assert_eq!(c.intent, Some(Intent::GoFirst));
        assert_eq!(c.lateral, Some(Side::Right));
        assert_eq!(c.direction, Some([1.0, 0.0]));

        let t = compose_utterance(
            Some(&b),
            &from,
            &Proposal::Yield(vec!["car_1".into()]),
            None,
            true,
        );
        assert_eq!(
            t,
            "Heading to charging spot B on the lower left. I will wait for car_1 to pass."
        );
        let c = parse_utterance(&t);
        assert_eq!(c.kinds, vec![PlaceKind::Charging]);
        assert_eq!(c.places, vec!["b".to_string()]);
        assert_eq!(c.intent, Some(Intent::Yield));
        let d = c.direction.unwrap_or_default();
        assert!(d[0] < 0.0 && d[1] > 0.0);

        let t = compose_utterance(Some(&s3), &from, &Proposal::BackOut, None, false);
        assert_eq!(
            t,
            "Heading to a parking spot on the upper left. I will back out and let you pass."
        );
        let c = parse_utterance(&t);
        assert_eq!(c.kinds, vec![PlaceKind::Parking]);
        assert!(c.places.is_empty());
        assert_eq!(c.intent, Some(Intent::BackOut));

        let t = compose_utterance(None, &from, &Proposal::Yield(vec![]), None, true);
        let c = parse_utterance(&t);
        assert_eq!(c.intent, Some(Intent::Stay));
        let t = compose_utterance(Some(&s3), &from, &Proposal::CarryOn, None, true);
        assert_eq!(parse_utterance(&t).intent, None);
    }

    #[test]
    fn offsets_are_said_to_a_tenth_of_a_metre_and_read_back() {
        assert_eq!(
            offset_phrase(40.0, 0.0).as_deref(),
            Some("40 m to the right")
        );
        assert_eq!(
            offset_phrase(-12.46, 3.04).as_deref(),
            Some("12.5 m to the left and 3 m down")
        );
        assert_eq!(offset_phrase(0.0, -0.25).as_deref(), Some("0.3 m up"));
        assert_eq!(offset_phrase(0.04, -0.04), None);
        assert_eq!(offset_phrase(f64::NAN, 1.0), None);
        assert_eq!(offset_phrase(1e12, 1.0), None);
        for (dx, dy) in [(40.0, 0.0), (-12.46, 3.04), (0.0, -0.25), (7.0, 7.77)] {
            let phrase = offset_phrase(dx, dy).unwrap_or_default();
            let text = format!("Heading to a point {phrase}. I will wait for you to pass.");
            let [x, y] = parse_utterance(&text).offset_m.unwrap_or([f64::NAN; 2]);
            assert!(
                (x - dx).abs() <= 0.05 + 1e-9 && (y - dy).abs() <= 0.05 + 1e-9,
                "{text}: {x}, {y}"
            );
        }
    }

    #[test]
    fn offsets_are_read_from_anyone() {
        assert_eq!(
            parse_offset("about 40m east, then 2 metres north"),
            Some([40.0, -2.0])
        );
        assert_eq!(
            parse_offset("a point 7.5 meters further down"),
            Some([0.0, 7.5])
        );
        assert_eq!(
            parse_offset("3 m to the left and 1 m to the left"),
            Some([-4.0, 0.0])
        );
        // A number of metres with no direction, or a direction with no metres, is no offset.
        assert_eq!(parse_offset("car_2 is 5 m away"), None);
        assert_eq!(parse_offset("I waited 5 minutes on the right"), None);
        assert_eq!(parse_offset("heading to spot 3 on the left"), None);
        assert_eq!(parse_offset("1000001 m right"), None);
        let junk = "9".repeat(5000) + " m right";
        assert_eq!(parse_offset(&junk), None);
        assert!(parse_utterance("Heading to the exit on the right.")
            .offset_m
            .is_none());
    }

    #[test]
    fn who_waits_is_read_from_the_subject() {
        let intent = |t: &str| parse_utterance(t).intent;
        assert_eq!(intent("I'll wait for you."), Some(Intent::Yield));
        assert_eq!(intent("please wait"), Some(Intent::GoFirst));
        assert_eq!(intent("Wait for me!"), Some(Intent::GoFirst));
        assert_eq!(intent("You go first."), Some(Intent::Yield));
        assert_eq!(intent("go ahead, I can wait"), Some(Intent::Yield));
        assert_eq!(intent("After you."), Some(Intent::Yield));
        assert_eq!(intent("let me pass please"), Some(Intent::GoFirst));
        assert_eq!(intent("I will let you pass"), Some(Intent::Yield));
        assert_eq!(intent("car_2 should hold"), Some(Intent::GoFirst));
        assert_eq!(intent("Coming through!"), Some(Intent::GoFirst));
        assert_eq!(intent("I'm backing out of the way"), Some(Intent::BackOut));
        assert_eq!(intent("I won't wait"), None);
        assert_eq!(intent("waiting here"), Some(Intent::Yield));
        assert_eq!(intent("hello there"), None);
    }

    #[test]
    fn lateral_words_are_not_directions() {
        let c = parse_utterance("I'll keep to my left while heading to the top.");
        assert_eq!(c.lateral, Some(Side::Left));
        assert_eq!(c.direction, Some([0.0, -1.0]));
        let c = parse_utterance("Keep to your right please");
        assert_eq!(c.lateral, None);
        let c = parse_utterance("turn left at the end, going to spot A");
        assert_eq!(c.lateral, None);
        assert_eq!(c.places, vec!["a".to_string()]);
    }

    #[test]
    fn origins_are_not_destinations() {
        let c = parse_utterance("Leaving spot 3, going to spot 7 to charge");
        assert_eq!(c.origins, vec!["3".to_string()]);
        assert_eq!(c.places, vec!["7".to_string()]);
        assert_eq!(c.kinds, vec![PlaceKind::Charging]);
        let c = parse_utterance("I need a spot to park");
        assert!(c.places.is_empty());
        assert_eq!(c.kinds, vec![PlaceKind::Parking]);
        let c = parse_utterance("going to spot a near the exit");
        assert_eq!(c.places, vec!["a".to_string()]);
    }

    #[test]
    fn side_vectors_in_image_frame() {
        let l = Side::Left.vector(0.0);
        assert!((l[0]).abs() < 1e-12 && (l[1] + 1.0).abs() < 1e-12);
        let r = Side::Right.vector(90.0);
        assert!((r[0] + 1.0).abs() < 1e-12 && r[1].abs() < 1e-12);
    }
}

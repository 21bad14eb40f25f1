//! Reading what a model wrote. Models wrap answers in Markdown fences, add a sentence of
//! preamble, label their answer ("Utterance: …"), quote it, or ramble; these functions keep
//! the part that answers the step and refuse an answer that has none. Every function is
//! total over any text (hostile input: any length, any characters).

use crate::backend::{BackendError, Step};

/// The longest utterance or instruction kept, characters (a model that writes an essay is
/// cut at a sentence end before this, or here).
pub const MAX_SENTENCE_TEXT: usize = 400;

/// The most program lines passed on to the parser (the DSL parser caps them too; this keeps
/// a runaway answer out of the decision log).
pub const MAX_PROGRAM_LINES: usize = 64;

/// The body of the first fenced block (```` ``` ```` or `~~~`, any info string), if the text
/// has one; an unclosed fence runs to the end.
pub fn fenced_block(text: &str) -> Option<String> {
    let mut inside: Option<(&str, Vec<&str>)> = None;
    for line in text.lines() {
        let t = line.trim_start();
        match &mut inside {
            None => {
                if let Some(fence) = ["```", "~~~"].into_iter().find(|f| t.starts_with(f)) {
                    inside = Some((fence, Vec::new()));
                }
            }
            Some((fence, body)) => {
                if t.starts_with(*fence) {
                    return Some(body.join("\n"));
                }
                body.push(line);
            }
        }
    }
    inside.map(|(_, body)| body.join("\n"))
}

/// A one- or two-sentence answer (utterance, instruction): the fenced block or the whole
/// text, without a leading label (`Utterance:`, `**Instruction:**`), surrounding quotes or
/// Markdown emphasis, on one line, cut at a sentence end within [`MAX_SENTENCE_TEXT`].
pub fn sentence(step: Step, text: &str) -> Result<String, BackendError> {
    let body = fenced_block(text).unwrap_or_else(|| text.to_string());
    let wrapping = |c: char| c == '"' || c == '\'' || c == '*' || c == '`' || c.is_whitespace();
    let mut lines = body
        .lines()
        .map(|l| l.trim_matches(wrapping))
        .filter(|l| !l.is_empty())
        .map(strip_label)
        .filter(|l| !l.is_empty());
    // The first non-empty line is the answer; later lines are usually the model explaining.
    let first = lines.next().unwrap_or_default();
    let clean: String = first
        .trim_matches(wrapping)
        .chars()
        .map(|c| if c.is_control() { ' ' } else { c })
        .collect();
    if clean.chars().filter(|c| c.is_alphabetic()).count() < 2 {
        return Err(BackendError::BadResponse {
            step,
            reason: format!("no {step} in the answer: {:?}", short(text)),
        });
    }
    Ok(cut_at_sentence(&clean, MAX_SENTENCE_TEXT))
}

/// Drops a leading `Label:` of one to three words (`Utterance:`, `My instruction:`,
/// `**Answer**:`), so the text after it is the answer.
fn strip_label(line: &str) -> &str {
    let Some((head, rest)) = line.split_once(':') else {
        return line;
    };
    let words = head
        .trim_matches(|c: char| c == '*' || c == '#' || c.is_whitespace())
        .split_whitespace()
        .count();
    let looks_like_label = (1..=3).contains(&words)
        && head
            .chars()
            .all(|c| c.is_alphanumeric() || c.is_whitespace() || c == '*' || c == '#' || c == '_');
    if looks_like_label && !rest.trim().is_empty() {
        rest.trim()
    } else {
        line
    }
}

/// `text` cut to at most `limit` characters, at the last sentence end inside the limit when
/// there is one.
fn cut_at_sentence(text: &str, limit: usize) -> String {
    if text.chars().count() <= limit {
        return text.to_string();
    }
    let head: String = text.chars().take(limit).collect();
    match head.rfind(['.', '!', '?']) {
        Some(i) if i > limit / 3 => head[..=i].to_string(),
        _ => head,
    }
}

/// The program text to hand to the DSL parser: the fenced block if there is one, else the
/// lines that look like calls (`name(…`), so a sentence of preamble does not become a
/// rejected line. Capped at [`MAX_PROGRAM_LINES`] lines. An answer with no call at all is
/// unusable (the caller falls back to the offline synthesizer).
pub fn program(text: &str) -> Result<String, BackendError> {
    let body = fenced_block(text).unwrap_or_else(|| text.to_string());
    let lines: Vec<&str> = body
        .lines()
        .map(str::trim)
        .filter(|l| looks_like_call(l))
        .take(MAX_PROGRAM_LINES)
        .collect();
    if lines.is_empty() {
        return Err(BackendError::BadResponse {
            step: Step::Program,
            reason: format!("no DSL call in the answer: {:?}", short(text)),
        });
    }
    Ok(lines.join("\n"))
}

/// `name(` at the start of the line, `name` an identifier: the shape of a DSL call (the
/// parser decides whether it is one).
fn looks_like_call(line: &str) -> bool {
    let Some((name, _)) = line.split_once('(') else {
        return false;
    };
    let name = name.trim();
    !name.is_empty()
        && name.len() <= 40
        && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        && name
            .chars()
            .next()
            .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
}

/// The most words the first line of a single-peer goal answer may have for a bare label
/// in it to count (`Spot 8 (0.7)`, `I think: 8`).
const MAX_BARE_TOKENS: usize = 4;

/// One peer's goal as the model named it.
#[derive(Debug, Clone, PartialEq)]
pub struct NamedGoal {
    /// The place's name, as the map spells it.
    pub place: String,
    /// The model's confidence when it gave one, in [0, 1].
    pub confidence: Option<f64>,
}

/// The goal the answer gives `peer`, one of `places`. Accepts `car_2: 8`, `car_2 -> 8 (0.7)`,
/// `{"car_2": "8"}` and, when the answer concerns one peer only, a bare label (`8`).
/// Place names are matched as whole tokens; a name of more than one character also
/// case-insensitively (a one-letter name like `A` only as written, so the article "a" in
/// "heading to a parking spot" is not read as place A).
pub fn goal_for(text: &str, peer: &str, places: &[&str], only_peer: bool) -> Option<NamedGoal> {
    let body = fenced_block(text).unwrap_or_else(|| text.to_string());
    let tokens_of = |s: &str| -> Vec<String> {
        s.split(|c: char| !(c.is_alphanumeric() || c == '_' || c == '-' || c == '.'))
            .map(|t| t.trim_matches('.').to_string())
            .filter(|t| !t.is_empty())
            .collect()
    };
    let place_in = |tokens: &[String]| -> Option<String> {
        tokens.iter().find_map(|t| {
            places
                .iter()
                .find(|p| *p == t || (p.len() > 1 && p.eq_ignore_ascii_case(t)))
                .map(|p| p.to_string())
        })
    };
    for line in body.lines() {
        // JSON answers put several peers on one line: split at commas and braces too.
        for piece in line.split([',', '{', '}', ';']) {
            let tokens = tokens_of(piece);
            let Some(at) = tokens.iter().position(|t| t == peer) else {
                continue;
            };
            if let Some(place) = place_in(&tokens[at + 1..]) {
                return Some(NamedGoal {
                    place,
                    confidence: confidence_in(&tokens[at + 1..]),
                });
            }
        }
    }
    if only_peer {
        // A bare label is the answer only when it is all the first line says (`8`,
        // `Spot 8.`); a label picked out of a longer text would be a guess.
        let first = body
            .lines()
            .map(str::trim)
            .find(|l| !l.is_empty())
            .unwrap_or_default();
        let tokens = tokens_of(first);
        if tokens.len() > MAX_BARE_TOKENS {
            return None;
        }
        if let Some(place) = place_in(&tokens) {
            return Some(NamedGoal {
                place,
                confidence: confidence_in(&tokens),
            });
        }
    }
    None
}

/// A probability among the tokens (`0.7`), if one is there.
fn confidence_in(tokens: &[String]) -> Option<f64> {
    tokens
        .iter()
        .filter(|t| t.contains('.'))
        .filter_map(|t| t.parse::<f64>().ok())
        .find(|p| (0.0..=1.0).contains(p))
}

/// The first 120 characters of an answer, for an error message.
fn short(text: &str) -> String {
    text.chars().take(120).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Any text at all: an answer or a refusal, never a panic, and within the caps.
        #[test]
        fn any_answer_is_read_or_refused_within_the_caps(text in "(?s).{0,2000}", lines in 0usize..200) {
            let text = format!("{text}\n{}", "wait(1, 2, \"car_1\")\n".repeat(lines));
            if let Ok(s) = sentence(Step::Utterance, &text) {
                prop_assert!(s.chars().count() <= MAX_SENTENCE_TEXT);
                prop_assert!(!s.contains('\n'));
            }
            if let Ok(p) = program(&text) {
                prop_assert!(p.lines().count() <= MAX_PROGRAM_LINES);
                prop_assert!(p.lines().all(looks_like_call));
            }
            let places = ["1", "8", "A", "exit_1"];
            if let Some(g) = goal_for(&text, "car_2", &places, true) {
                prop_assert!(places.contains(&g.place.as_str()));
                prop_assert!(g.confidence.is_none_or(|c| (0.0..=1.0).contains(&c)));
            }
        }
    }

    #[test]
    fn fences_labels_and_quotes_are_stripped() {
        let a = "Sure! Here is my utterance:\n```\n\"Utterance: Heading to the exit on the right, please wait.\"\n```\nHope this helps.";
        assert_eq!(
            sentence(Step::Utterance, a).expect("an utterance"),
            "Heading to the exit on the right, please wait."
        );
        assert_eq!(
            sentence(
                Step::Instruction,
                "**Instruction:** Wait for car_2 to pass."
            )
            .expect("an instruction"),
            "Wait for car_2 to pass."
        );
    }

    #[test]
    fn a_colon_inside_the_sentence_is_not_a_label() {
        let s = "I will go first: please hold at the aisle end.";
        assert_eq!(sentence(Step::Utterance, s).expect("kept"), s);
    }

    #[test]
    fn long_text_is_cut_at_a_sentence_end() {
        let a = "I go first. ".repeat(100);
        let s = sentence(Step::Utterance, &a).expect("kept");
        assert!(s.chars().count() <= MAX_SENTENCE_TEXT);
        assert!(s.ends_with('.'));
    }

    #[test]
    fn an_answer_without_words_is_refused() {
        for a in ["", "   ", "```\n```", "42", "\u{0}\u{1}"] {
            assert!(sentence(Step::Utterance, a).is_err(), "{a:?}");
        }
    }

    #[test]
    fn program_keeps_the_calls_of_the_fenced_block() {
        let a = "Here you go:\n```python\nselect_path(1, \"car_1\")\n# wait for car_2\nwait(3, 5, \"car_1\")\n```\nThis lets car_2 pass.";
        assert_eq!(
            program(a).expect("a program"),
            "select_path(1, \"car_1\")\nwait(3, 5, \"car_1\")"
        );
        let bare = "I will select path 1.\nselect_path(1, 'car_1')\nThat is all.";
        assert_eq!(program(bare).expect("a program"), "select_path(1, 'car_1')");
    }

    #[test]
    fn program_refuses_prose_and_caps_runaway_answers() {
        assert!(program("I think car_1 should wait (briefly).").is_err());
        let many = "wait(1, 1, \"car_1\")\n".repeat(10_000);
        assert_eq!(
            program(&many).expect("capped").lines().count(),
            MAX_PROGRAM_LINES
        );
    }

    #[test]
    fn goals_are_read_in_the_forms_models_write() {
        let places = ["1", "8", "A"];
        let g = goal_for("car_2: 8 (0.7)\ncar_3: A", "car_2", &places, false).expect("car_2");
        assert_eq!(g.place, "8");
        assert_eq!(g.confidence, Some(0.7));
        let g = goal_for(
            "{\"car_2\": \"1\", \"car_3\": \"A\"}",
            "car_3",
            &places,
            false,
        )
        .expect("car_3");
        assert_eq!(g.place, "A");
        assert_eq!(
            goal_for("car_2 is going to a spot", "car_2", &places, true),
            None
        );
        let exit = ["exit_1"];
        assert_eq!(
            goal_for("car_2: EXIT_1", "car_2", &exit, false).map(|g| g.place),
            Some("exit_1".into())
        );
        assert_eq!(
            goal_for("8", "car_2", &places, true).map(|g| g.place),
            Some("8".into())
        );
        assert_eq!(goal_for("8", "car_2", &places, false), None);
        assert_eq!(
            goal_for("Spot 8 (0.7)", "car_2", &places, true).map(|g| g.place),
            Some("8".into())
        );
        assert_eq!(
            goal_for(
                "As a model I cannot know, maybe 1 of them\n8",
                "car_2",
                &places,
                true
            ),
            None
        );
        assert_eq!(goal_for("car_2: 99", "car_2", &places, false), None);
        assert_eq!(goal_for("car_22: 8", "car_2", &places, false), None);
    }
}

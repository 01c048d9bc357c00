//! Which drones a command is for.

use crate::SwarmError;
use serde::Deserialize;

/// `all`, one id, or a list of ids. In JSON: `"all"`, `"d1"` or `["d1", "d2"]`; in the command
/// language: `all` or ids joined by commas (`d1,d2`).
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(untagged)]
pub enum Selection {
    /// One id, or `all` for every drone.
    One(String),
    /// A list of ids.
    Many(Vec<String>),
}

impl Selection {
    /// The command language's form: `all` or `d1,d2`.
    pub fn parse(text: &str) -> Selection {
        if text == "all" || !text.contains(',') {
            Selection::One(text.to_string())
        } else {
            Selection::Many(text.split(',').map(str::to_string).collect())
        }
    }

    /// The selected ids, in the order given (`all`: the swarm's order), each one of `ids`.
    pub fn resolve(&self, ids: &[String]) -> Result<Vec<String>, SwarmError> {
        let wanted: Vec<String> = match self {
            Selection::One(a) if a == "all" => return Ok(ids.to_vec()),
            Selection::One(one) => vec![one.clone()],
            Selection::Many(list) => list.clone(),
        };
        if let Some(unknown) = wanted.iter().find(|w| !ids.contains(w)) {
            return Err(SwarmError::UnknownDrone {
                id: unknown.clone(),
                have: ids.join(", "),
            });
        }
        if wanted.is_empty() {
            return Err(SwarmError::NoneSelected);
        }
        Ok(wanted)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ids() -> Vec<String> {
        ["d1", "d2", "d3"].map(String::from).to_vec()
    }

    #[test]
    fn all_one_and_lists_resolve_against_the_swarm() {
        assert_eq!(Selection::parse("all").resolve(&ids()).unwrap(), ids());
        assert_eq!(Selection::parse("d2").resolve(&ids()).unwrap(), ["d2"]);
        assert_eq!(
            Selection::parse("d3,d1").resolve(&ids()).unwrap(),
            ["d3", "d1"]
        );
        let json: Selection = serde_json::from_str(r#"["d1","d2"]"#).unwrap();
        assert_eq!(json, Selection::parse("d1,d2"));
        let json: Selection = serde_json::from_str(r#""all""#).unwrap();
        assert_eq!(json.resolve(&ids()).unwrap(), ids());
    }

    #[test]
    fn unknown_or_empty_selections_are_refused() {
        let e = Selection::parse("d1,d9").resolve(&ids()).unwrap_err();
        assert_eq!(e.to_string(), "no drone \"d9\" (have d1, d2, d3)");
        assert!(matches!(
            Selection::Many(vec![]).resolve(&ids()),
            Err(SwarmError::NoneSelected)
        ));
        assert!(Selection::parse("").resolve(&ids()).is_err());
    }
}

//! How a value past its limit is worded (`at most 16 allowed, got 17`, `must be at least 2,
//! got 1`): the words of the server's own field checks, so that a client reads one wording
//! whichever layer refused. A server test holds the two together.

/// The rule broken by `got` above `limit`.
pub fn at_most(limit: impl std::fmt::Display, got: impl std::fmt::Display) -> String {
    format!("at most {limit} allowed, got {got}")
}

/// The rule broken by `got` below `least`.
pub fn at_least(least: impl std::fmt::Display, got: impl std::fmt::Display) -> String {
    format!("must be at least {least}, got {got}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_words_name_the_limit_and_the_value() {
        assert_eq!(at_most(16, 17), "at most 16 allowed, got 17");
        assert_eq!(at_least(2, 1), "must be at least 2, got 1");
    }
}

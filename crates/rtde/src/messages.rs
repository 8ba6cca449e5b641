//! The controller's text messages as a client keeps them: a ring of fixed-size entries filled
//! without allocating (a controller that sends a message every cycle must not make the real-time
//! loop allocate), the oldest overwritten when full and the overwritten ones counted.

use crate::codec::Level;

/// Longest text kept (bytes): the wire's length byte allows 255.
pub const TEXT_MAX: usize = 255;

/// Messages kept, the newest.
pub const RING: usize = 16;

/// A text of at most [`TEXT_MAX`] bytes, stored inline.
#[derive(Clone, Copy)]
pub struct FixedText {
    len: u8,
    bytes: [u8; TEXT_MAX],
}

impl FixedText {
    const EMPTY: Self = Self { len: 0, bytes: [0; TEXT_MAX] };

    /// `raw` as UTF-8, each invalid byte sequence (a Latin-1 `°` from a controller) shown as `?`,
    /// cut at [`TEXT_MAX`] bytes on a character boundary.
    fn from_raw(raw: &[u8]) -> Self {
        let mut t = Self::EMPTY;
        let mut n = 0;
        'chunks: for chunk in raw.utf8_chunks() {
            for c in chunk.valid().chars() {
                let w = c.len_utf8();
                if n + w > TEXT_MAX {
                    break 'chunks;
                }
                c.encode_utf8(&mut t.bytes[n..n + w]);
                n += w;
            }
            if !chunk.invalid().is_empty() {
                if n == TEXT_MAX {
                    break;
                }
                t.bytes[n] = b'?';
                n += 1;
            }
        }
        t.len = n as u8;
        t
    }

    /// The text.
    pub fn as_str(&self) -> &str {
        std::str::from_utf8(&self.bytes[..usize::from(self.len)]).unwrap_or("")
    }
}

impl std::fmt::Debug for FixedText {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.as_str().fmt(f)
    }
}

/// A text message from the controller.
#[derive(Debug, Clone, Copy)]
pub struct TextMessage {
    /// Level.
    pub level: Level,
    source: FixedText,
    message: FixedText,
}

impl TextMessage {
    /// The message.
    pub fn message(&self) -> &str {
        self.message.as_str()
    }

    /// Its source.
    pub fn source(&self) -> &str {
        self.source.as_str()
    }
}

/// The newest [`RING`] messages, and how many older ones were overwritten.
#[derive(Debug, Clone)]
pub struct Messages {
    ring: [TextMessage; RING],
    /// Messages received in all.
    received: u64,
}

impl Default for Messages {
    fn default() -> Self {
        let empty = TextMessage { level: Level::Info, source: FixedText::EMPTY, message: FixedText::EMPTY };
        Self { ring: [empty; RING], received: 0 }
    }
}

impl Messages {
    /// Keeps a message (the oldest goes when the ring is full). No allocation.
    pub fn push(&mut self, level: Level, source: &[u8], message: &[u8]) {
        let slot = (self.received % RING as u64) as usize;
        self.ring[slot] =
            TextMessage { level, source: FixedText::from_raw(source), message: FixedText::from_raw(message) };
        self.received += 1;
    }

    /// Messages received in all.
    pub fn received(&self) -> u64 {
        self.received
    }

    /// Messages overwritten by newer ones (received but no longer kept).
    pub fn dropped(&self) -> u64 {
        self.received.saturating_sub(RING as u64)
    }

    /// The kept messages, oldest first.
    pub fn iter(&self) -> impl Iterator<Item = &TextMessage> {
        let kept = self.received.min(RING as u64) as usize;
        let first = (self.received - kept as u64) as usize;
        (0..kept).map(move |k| &self.ring[(first + k) % RING])
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn the_newest_are_kept_in_order_and_the_overwritten_counted() {
        let mut m = Messages::default();
        for k in 0..(RING + 3) {
            m.push(Level::Warning, b"src", format!("m{k}").as_bytes());
        }
        let kept: Vec<String> = m.iter().map(|t| t.message().to_owned()).collect();
        assert_eq!(kept.len(), RING);
        assert_eq!(kept[0], "m3");
        assert_eq!(kept[RING - 1], format!("m{}", RING + 2));
        assert_eq!((m.received(), m.dropped()), (RING as u64 + 3, 3));
    }

    #[test]
    fn a_long_text_is_cut_on_a_character_and_invalid_bytes_shown_as_question_marks() {
        let mut m = Messages::default();
        let long = "é".repeat(200).into_bytes(); // 400 bytes: cut at 255, inside an `é`
        m.push(Level::Info, b"j\xb0 5", &long);
        let t = m.iter().next().unwrap();
        assert_eq!(t.message(), "é".repeat(127));
        assert_eq!(t.source(), "j? 5", "a Latin-1 degree sign");
    }
}

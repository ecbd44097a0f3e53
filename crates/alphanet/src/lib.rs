//! The alpha-net: an MLP with a hand-written backward, the bounded head that keeps the poles valid, Adam, and serde save/load.

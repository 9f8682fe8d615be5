"""The site core: what both site processes share (tick, loop, safety, mapping holder, recording)."""

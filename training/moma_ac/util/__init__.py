"""Small helpers every layer uses: the error type, atomic file writes, the one-writer run lock, child-process
lifetimes and matplotlib figures. Imports nothing else of moma_ac."""

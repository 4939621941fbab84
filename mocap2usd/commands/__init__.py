"""The commands: each reads a take (or a capture), applies its one operation and writes."""

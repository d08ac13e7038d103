"""Test oracles: independent implementations the generated code is checked against (never on the hot path)."""

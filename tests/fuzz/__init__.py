"""Fuzz harnesses (atheris) for every entry point that parses bytes: see docs/fuzzing.md."""

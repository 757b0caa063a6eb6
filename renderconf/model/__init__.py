"""The model: what a case says (case, scene, features, capabilities, a target's declared
precision) and what a renderer gives back (frame). Everything else is built on it; it
imports nothing of renderconf's but the shared error and text helpers."""

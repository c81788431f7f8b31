"""Demonstrations: scripted-expert episodes collected into local Minari datasets (``demos``) and the typed
in-memory episodes the rest of the code consumes (``episodes``)."""

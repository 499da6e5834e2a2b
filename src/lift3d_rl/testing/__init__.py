"""Test doubles shipped with the library (a loopback stand-in for the Hugging Face hub)."""

"""Test fakes (lerobot keeps them in tests/mocks): a scripted OpenAI-compatible chat server."""

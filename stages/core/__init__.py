"""Core machinery shared by every stage: artifacts, errors, hashing, seeding, logging."""

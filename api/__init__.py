"""The FastAPI matching service (DESIGN sections 8 and 9); filled by a later issue."""

"""Scoring tracks against recorded truth (CLEAR MOT on the leg_tracker benchmark bags)."""

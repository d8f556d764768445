"""The planar pusher-slider problem: mechanics, transcriptions and start point."""

from problems.pushing.model import STATE_NAMES, SliderModel
from problems.pushing.transcription import FRICTIONS, TRANSCRIPTIONS, build

__all__ = ["build", "SliderModel", "STATE_NAMES", "TRANSCRIPTIONS", "FRICTIONS"]

"""The world side: vehicle dynamics, rotors, ground contact and sensors. Never imports flightstack."""

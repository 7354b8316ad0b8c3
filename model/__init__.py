"""ettrack.model"""

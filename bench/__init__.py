"""ettrack.bench"""

"""ettrack.runtime"""

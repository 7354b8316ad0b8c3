"""ettrack.export"""

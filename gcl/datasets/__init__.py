"""gcl.datasets"""

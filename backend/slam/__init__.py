"""The SLAM algorithm: pure numpy, no web framework and no asyncio."""

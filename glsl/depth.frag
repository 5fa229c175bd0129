#version 430 core
// Early depth pre-pass: depth only (colour writes are masked off).
void main() {
}

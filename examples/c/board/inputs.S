/* The view's inputs in flash, 16-aligned: the weight blob and the exported scene (little-endian
 * f32). The file names come from the build as quoted strings (scripts/c-example.sh). */
    .section .rodata.inputs, "a"
    .balign 16
    .global board_blob, board_blob_end
board_blob:
    .incbin BLOB_FILE
board_blob_end:
    .balign 16
    .global board_images
board_images:
    .incbin IMAGES_FILE
    .balign 16
    .global board_mono_depth
board_mono_depth:
    .incbin MONO_DEPTH_FILE
    .balign 16
    .global board_mono_normal
board_mono_normal:
    .incbin MONO_NORMAL_FILE

# Quantization-table registry for kaguyadem.compression.jpeg (8x8 tables, natural row-major order:
# row = vertical frequency u, column = horizontal frequency v, DC top-left).
#
# Each entry: name, source ("JAXA" = JAXA's own table, "derived" = a stand-in made here),
# description, values (64 positive integers, here as 8 rows of 8; a flat list also works).
#
# ONLY SF008S_A IS A JAXA TABLE. JAXA used 32 tables onboard Kaguya TC but has not published
# 31 of them. The 31 "DRV_*" entries are NOT JAXA's tables: they are stand-ins that span mild
# to strong compression on the family SF008S_A belongs to (SF008S_A equals the JPEG Annex K
# luminance table scaled with the IJG formula at 16% in 62 of 64 entries). They were made with
# kaguyadem.compression.jpeg.annex_k_scaled(scale, tilt):
#   DRV_Snnn        q = (q_annexK * nnn + 50) // 100, clamped to 1..255 (IJG / libjpeg scaling)
#   DRV_Snnn_STEEP  DRV_Snnn * (1 + 0.8 * ((u+v)/14 - 0.5)), rounded half up, clamped 1..255
#   DRV_Snnn_FLAT   DRV_Snnn * (1 - 0.6 * ((u+v)/14 - 0.5)), rounded half up, clamped 1..255
#
# To use JAXA's real tables, put them in a file of this format and point the workflow at it
# (kaguyadem.compression.jpeg.set_registry_file / load_registry(extra_path=...)): entries there override
# these by name and new names are added.
tables:
  - name: SF008S_A
    source: JAXA
    description: >-
      JAXA's table SF008S_A, used for about 56% of TC images (Iwashita et al. 2025). Equals the Annex K luminance table IJG-scaled at 16% except two entries of row 7 (20 20 instead of 19 19).
    values:
      - [  3,   2,   2,   3,   4,   6,   8,  10]
      - [  2,   2,   2,   3,   4,   9,  10,   9]
      - [  2,   2,   3,   4,   6,   9,  11,   9]
      - [  2,   3,   4,   5,   8,  14,  13,  10]
      - [  3,   4,   6,   9,  11,  17,  16,  12]
      - [  4,   6,   9,  10,  13,  17,  18,  15]
      - [  8,  10,  12,  14,  16,  20,  20,  16]
      - [ 12,  15,  15,  16,  18,  16,  16,  16]
  - name: DRV_S005
    source: derived
    description: >-
      NOT a JAXA table: stand-in, JPEG Annex K luminance table IJG-scaled at 5% ((q*5+50)//100, clamped to 1..255).
    values:
      - [  1,   1,   1,   1,   1,   2,   3,   3]
      - [  1,   1,   1,   1,   1,   3,   3,   3]
      - [  1,   1,   1,   1,   2,   3,   3,   3]
      - [  1,   1,   1,   1,   3,   4,   4,   3]
      - [  1,   1,   2,   3,   3,   5,   5,   4]
      - [  1,   2,   3,   3,   4,   5,   6,   5]
      - [  2,   3,   4,   4,   5,   6,   6,   5]
      - [  4,   5,   5,   5,   6,   5,   5,   5]
  - name: DRV_S006
    source: derived
    description: >-
      NOT a JAXA table: stand-in, JPEG Annex K luminance table IJG-scaled at 6% ((q*6+50)//100, clamped to 1..255).
    values:
      - [  1,   1,   1,   1,   1,   2,   3,   4]
      - [  1,   1,   1,   1,   2,   3,   4,   3]
      - [  1,   1,   1,   1,   2,   3,   4,   3]
      - [  1,   1,   1,   2,   3,   5,   5,   4]
      - [  1,   1,   2,   3,   4,   7,   6,   5]
      - [  1,   2,   3,   4,   5,   6,   7,   6]
      - [  3,   4,   5,   5,   6,   7,   7,   6]
      - [  4,   6,   6,   6,   7,   6,   6,   6]
  - name: DRV_S008
    source: derived
    description: >-
      NOT a JAXA table: stand-in, JPEG Annex K luminance table IJG-scaled at 8% ((q*8+50)//100, clamped to 1..255).
    values:
      - [  1,   1,   1,   1,   2,   3,   4,   5]
      - [  1,   1,   1,   2,   2,   5,   5,   4]
      - [  1,   1,   1,   2,   3,   5,   6,   4]
      - [  1,   1,   2,   2,   4,   7,   6,   5]
      - [  1,   2,   3,   4,   5,   9,   8,   6]
      - [  2,   3,   4,   5,   6,   8,   9,   7]
      - [  4,   5,   6,   7,   8,  10,  10,   8]
      - [  6,   7,   8,   8,   9,   8,   8,   8]
  - name: DRV_S010
    source: derived
    description: >-
      NOT a JAXA table: stand-in, JPEG Annex K luminance table IJG-scaled at 10% ((q*10+50)//100, clamped to 1..255).
    values:
      - [  2,   1,   1,   2,   2,   4,   5,   6]
      - [  1,   1,   1,   2,   3,   6,   6,   6]
      - [  1,   1,   2,   2,   4,   6,   7,   6]
      - [  1,   2,   2,   3,   5,   9,   8,   6]
      - [  2,   2,   4,   6,   7,  11,  10,   8]
      - [  2,   4,   6,   6,   8,  10,  11,   9]
      - [  5,   6,   8,   9,  10,  12,  12,  10]
      - [  7,   9,  10,  10,  11,  10,  10,  10]
  - name: DRV_S012
    source: derived
    description: >-
      NOT a JAXA table: stand-in, JPEG Annex K luminance table IJG-scaled at 12% ((q*12+50)//100, clamped to 1..255).
    values:
      - [  2,   1,   1,   2,   3,   5,   6,   7]
      - [  1,   1,   2,   2,   3,   7,   7,   7]
      - [  2,   2,   2,   3,   5,   7,   8,   7]
      - [  2,   2,   3,   3,   6,  10,  10,   7]
      - [  2,   3,   4,   7,   8,  13,  12,   9]
      - [  3,   4,   7,   8,  10,  12,  14,  11]
      - [  6,   8,   9,  10,  12,  15,  14,  12]
      - [  9,  11,  11,  12,  13,  12,  12,  12]
  - name: DRV_S014
    source: derived
    description: >-
      NOT a JAXA table: stand-in, JPEG Annex K luminance table IJG-scaled at 14% ((q*14+50)//100, clamped to 1..255).
    values:
      - [  2,   2,   1,   2,   3,   6,   7,   9]
      - [  2,   2,   2,   3,   4,   8,   8,   8]
      - [  2,   2,   2,   3,   6,   8,  10,   8]
      - [  2,   2,   3,   4,   7,  12,  11,   9]
      - [  3,   3,   5,   8,  10,  15,  14,  11]
      - [  3,   5,   8,   9,  11,  15,  16,  13]
      - [  7,   9,  11,  12,  14,  17,  17,  14]
      - [ 10,  13,  13,  14,  16,  14,  14,  14]
  - name: DRV_S016
    source: derived
    description: >-
      NOT a JAXA table: stand-in, JPEG Annex K luminance table IJG-scaled at 16% ((q*16+50)//100, clamped to 1..255).
    values:
      - [  3,   2,   2,   3,   4,   6,   8,  10]
      - [  2,   2,   2,   3,   4,   9,  10,   9]
      - [  2,   2,   3,   4,   6,   9,  11,   9]
      - [  2,   3,   4,   5,   8,  14,  13,  10]
      - [  3,   4,   6,   9,  11,  17,  16,  12]
      - [  4,   6,   9,  10,  13,  17,  18,  15]
      - [  8,  10,  12,  14,  16,  19,  19,  16]
      - [ 12,  15,  15,  16,  18,  16,  16,  16]
  - name: DRV_S018
    source: derived
    description: >-
      NOT a JAXA table: stand-in, JPEG Annex K luminance table IJG-scaled at 18% ((q*18+50)//100, clamped to 1..255).
    values:
      - [  3,   2,   2,   3,   4,   7,   9,  11]
      - [  2,   2,   3,   3,   5,  10,  11,  10]
      - [  3,   2,   3,   4,   7,  10,  12,  10]
      - [  3,   3,   4,   5,   9,  16,  14,  11]
      - [  3,   4,   7,  10,  12,  20,  19,  14]
      - [  4,   6,  10,  12,  15,  19,  20,  17]
      - [  9,  12,  14,  16,  19,  22,  22,  18]
      - [ 13,  17,  17,  18,  20,  18,  19,  18]
  - name: DRV_S020
    source: derived
    description: >-
      NOT a JAXA table: stand-in, JPEG Annex K luminance table IJG-scaled at 20% ((q*20+50)//100, clamped to 1..255).
    values:
      - [  3,   2,   2,   3,   5,   8,  10,  12]
      - [  2,   2,   3,   4,   5,  12,  12,  11]
      - [  3,   3,   3,   5,   8,  11,  14,  11]
      - [  3,   3,   4,   6,  10,  17,  16,  12]
      - [  4,   4,   7,  11,  14,  22,  21,  15]
      - [  5,   7,  11,  13,  16,  21,  23,  18]
      - [ 10,  13,  16,  17,  21,  24,  24,  20]
      - [ 14,  18,  19,  20,  22,  20,  21,  20]
  - name: DRV_S022
    source: derived
    description: >-
      NOT a JAXA table: stand-in, JPEG Annex K luminance table IJG-scaled at 22% ((q*22+50)//100, clamped to 1..255).
    values:
      - [  4,   2,   2,   4,   5,   9,  11,  13]
      - [  3,   3,   3,   4,   6,  13,  13,  12]
      - [  3,   3,   4,   5,   9,  13,  15,  12]
      - [  3,   4,   5,   6,  11,  19,  18,  14]
      - [  4,   5,   8,  12,  15,  24,  23,  17]
      - [  5,   8,  12,  14,  18,  23,  25,  20]
      - [ 11,  14,  17,  19,  23,  27,  26,  22]
      - [ 16,  20,  21,  22,  25,  22,  23,  22]
  - name: DRV_S025
    source: derived
    description: >-
      NOT a JAXA table: stand-in, JPEG Annex K luminance table IJG-scaled at 25% ((q*25+50)//100, clamped to 1..255).
    values:
      - [  4,   3,   3,   4,   6,  10,  13,  15]
      - [  3,   3,   4,   5,   7,  15,  15,  14]
      - [  4,   3,   4,   6,  10,  14,  17,  14]
      - [  4,   4,   6,   7,  13,  22,  20,  16]
      - [  5,   6,   9,  14,  17,  27,  26,  19]
      - [  6,   9,  14,  16,  20,  26,  28,  23]
      - [ 12,  16,  20,  22,  26,  30,  30,  25]
      - [ 18,  23,  24,  25,  28,  25,  26,  25]
  - name: DRV_S028
    source: derived
    description: >-
      NOT a JAXA table: stand-in, JPEG Annex K luminance table IJG-scaled at 28% ((q*28+50)//100, clamped to 1..255).
    values:
      - [  4,   3,   3,   4,   7,  11,  14,  17]
      - [  3,   3,   4,   5,   7,  16,  17,  15]
      - [  4,   4,   4,   7,  11,  16,  19,  16]
      - [  4,   5,   6,   8,  14,  24,  22,  17]
      - [  5,   6,  10,  16,  19,  31,  29,  22]
      - [  7,  10,  15,  18,  23,  29,  32,  26]
      - [ 14,  18,  22,  24,  29,  34,  34,  28]
      - [ 20,  26,  27,  27,  31,  28,  29,  28]
  - name: DRV_S032
    source: derived
    description: >-
      NOT a JAXA table: stand-in, JPEG Annex K luminance table IJG-scaled at 32% ((q*32+50)//100, clamped to 1..255).
    values:
      - [  5,   4,   3,   5,   8,  13,  16,  20]
      - [  4,   4,   4,   6,   8,  19,  19,  18]
      - [  4,   4,   5,   8,  13,  18,  22,  18]
      - [  4,   5,   7,   9,  16,  28,  26,  20]
      - [  6,   7,  12,  18,  22,  35,  33,  25]
      - [  8,  11,  18,  20,  26,  33,  36,  29]
      - [ 16,  20,  25,  28,  33,  39,  38,  32]
      - [ 23,  29,  30,  31,  36,  32,  33,  32]
  - name: DRV_S036
    source: derived
    description: >-
      NOT a JAXA table: stand-in, JPEG Annex K luminance table IJG-scaled at 36% ((q*36+50)//100, clamped to 1..255).
    values:
      - [  6,   4,   4,   6,   9,  14,  18,  22]
      - [  4,   4,   5,   7,   9,  21,  22,  20]
      - [  5,   5,   6,   9,  14,  21,  25,  20]
      - [  5,   6,   8,  10,  18,  31,  29,  22]
      - [  6,   8,  13,  20,  24,  39,  37,  28]
      - [  9,  13,  20,  23,  29,  37,  41,  33]
      - [ 18,  23,  28,  31,  37,  44,  43,  36]
      - [ 26,  33,  34,  35,  40,  36,  37,  36]
  - name: DRV_S040
    source: derived
    description: >-
      NOT a JAXA table: stand-in, JPEG Annex K luminance table IJG-scaled at 40% ((q*40+50)//100, clamped to 1..255).
    values:
      - [  6,   4,   4,   6,  10,  16,  20,  24]
      - [  5,   5,   6,   8,  10,  23,  24,  22]
      - [  6,   5,   6,  10,  16,  23,  28,  22]
      - [  6,   7,   9,  12,  20,  35,  32,  25]
      - [  7,   9,  15,  22,  27,  44,  41,  31]
      - [ 10,  14,  22,  26,  32,  42,  45,  37]
      - [ 20,  26,  31,  35,  41,  48,  48,  40]
      - [ 29,  37,  38,  39,  45,  40,  41,  40]
  - name: DRV_S045
    source: derived
    description: >-
      NOT a JAXA table: stand-in, JPEG Annex K luminance table IJG-scaled at 45% ((q*45+50)//100, clamped to 1..255).
    values:
      - [  7,   5,   5,   7,  11,  18,  23,  27]
      - [  5,   5,   6,   9,  12,  26,  27,  25]
      - [  6,   6,   7,  11,  18,  26,  31,  25]
      - [  6,   8,  10,  13,  23,  39,  36,  28]
      - [  8,  10,  17,  25,  31,  49,  46,  35]
      - [ 11,  16,  25,  29,  36,  47,  51,  41]
      - [ 22,  29,  35,  39,  46,  54,  54,  45]
      - [ 32,  41,  43,  44,  50,  45,  46,  45]
  - name: DRV_S050
    source: derived
    description: >-
      NOT a JAXA table: stand-in, JPEG Annex K luminance table IJG-scaled at 50% ((q*50+50)//100, clamped to 1..255).
    values:
      - [  8,   6,   5,   8,  12,  20,  26,  31]
      - [  6,   6,   7,  10,  13,  29,  30,  28]
      - [  7,   7,   8,  12,  20,  29,  35,  28]
      - [  7,   9,  11,  15,  26,  44,  40,  31]
      - [  9,  11,  19,  28,  34,  55,  52,  39]
      - [ 12,  18,  28,  32,  41,  52,  57,  46]
      - [ 25,  32,  39,  44,  52,  61,  60,  51]
      - [ 36,  46,  48,  49,  56,  50,  52,  50]
  - name: DRV_S056
    source: derived
    description: >-
      NOT a JAXA table: stand-in, JPEG Annex K luminance table IJG-scaled at 56% ((q*56+50)//100, clamped to 1..255).
    values:
      - [  9,   6,   6,   9,  13,  22,  29,  34]
      - [  7,   7,   8,  11,  15,  32,  34,  31]
      - [  8,   7,   9,  13,  22,  32,  39,  31]
      - [  8,  10,  12,  16,  29,  49,  45,  35]
      - [ 10,  12,  21,  31,  38,  61,  58,  43]
      - [ 13,  20,  31,  36,  45,  58,  63,  52]
      - [ 27,  36,  44,  49,  58,  68,  67,  57]
      - [ 40,  52,  53,  55,  63,  56,  58,  55]
  - name: DRV_S063
    source: derived
    description: >-
      NOT a JAXA table: stand-in, JPEG Annex K luminance table IJG-scaled at 63% ((q*63+50)//100, clamped to 1..255).
    values:
      - [ 10,   7,   6,  10,  15,  25,  32,  38]
      - [  8,   8,   9,  12,  16,  37,  38,  35]
      - [  9,   8,  10,  15,  25,  36,  43,  35]
      - [  9,  11,  14,  18,  32,  55,  50,  39]
      - [ 11,  14,  23,  35,  43,  69,  65,  49]
      - [ 15,  22,  35,  40,  51,  66,  71,  58]
      - [ 31,  40,  49,  55,  65,  76,  76,  64]
      - [ 45,  58,  60,  62,  71,  63,  65,  62]
  - name: DRV_S071
    source: derived
    description: >-
      NOT a JAXA table: stand-in, JPEG Annex K luminance table IJG-scaled at 71% ((q*71+50)//100, clamped to 1..255).
    values:
      - [ 11,   8,   7,  11,  17,  28,  36,  43]
      - [  9,   9,  10,  13,  18,  41,  43,  39]
      - [ 10,   9,  11,  17,  28,  40,  49,  40]
      - [ 10,  12,  16,  21,  36,  62,  57,  44]
      - [ 13,  16,  26,  40,  48,  77,  73,  55]
      - [ 17,  25,  39,  45,  58,  74,  80,  65]
      - [ 35,  45,  55,  62,  73,  86,  85,  72]
      - [ 51,  65,  67,  70,  80,  71,  73,  70]
  - name: DRV_S080
    source: derived
    description: >-
      NOT a JAXA table: stand-in, JPEG Annex K luminance table IJG-scaled at 80% ((q*80+50)//100, clamped to 1..255).
    values:
      - [ 13,   9,   8,  13,  19,  32,  41,  49]
      - [ 10,  10,  11,  15,  21,  46,  48,  44]
      - [ 11,  10,  13,  19,  32,  46,  55,  45]
      - [ 11,  14,  18,  23,  41,  70,  64,  50]
      - [ 14,  18,  30,  45,  54,  87,  82,  62]
      - [ 19,  28,  44,  51,  65,  83,  90,  74]
      - [ 39,  51,  62,  70,  82,  97,  96,  81]
      - [ 58,  74,  76,  78,  90,  80,  82,  79]
  - name: DRV_S090
    source: derived
    description: >-
      NOT a JAXA table: stand-in, JPEG Annex K luminance table IJG-scaled at 90% ((q*90+50)//100, clamped to 1..255).
    values:
      - [ 14,  10,   9,  14,  22,  36,  46,  55]
      - [ 11,  11,  13,  17,  23,  52,  54,  50]
      - [ 13,  12,  14,  22,  36,  51,  62,  50]
      - [ 13,  15,  20,  26,  46,  78,  72,  56]
      - [ 16,  20,  33,  50,  61,  98,  93,  69]
      - [ 22,  32,  50,  58,  73,  94, 102,  83]
      - [ 44,  58,  70,  78,  93, 109, 108,  91]
      - [ 65,  83,  86,  88, 101,  90,  93,  89]
  - name: DRV_S100
    source: derived
    description: >-
      NOT a JAXA table: stand-in, JPEG Annex K luminance table IJG-scaled at 100% ((q*100+50)//100, clamped to 1..255).
    values:
      - [ 16,  11,  10,  16,  24,  40,  51,  61]
      - [ 12,  12,  14,  19,  26,  58,  60,  55]
      - [ 14,  13,  16,  24,  40,  57,  69,  56]
      - [ 14,  17,  22,  29,  51,  87,  80,  62]
      - [ 18,  22,  37,  56,  68, 109, 103,  77]
      - [ 24,  35,  55,  64,  81, 104, 113,  92]
      - [ 49,  64,  78,  87, 103, 121, 120, 101]
      - [ 72,  92,  95,  98, 112, 100, 103,  99]
  - name: DRV_S010_STEEP
    source: derived
    description: >-
      NOT a JAXA table: stand-in, Annex K luminance IJG-scaled at 10% then tilted by 1 + 0.8*((u+v)/14 - 0.5) (high frequencies quantized harder, low ones softer).
    values:
      - [  1,   1,   1,   2,   2,   4,   5,   6]
      - [  1,   1,   1,   2,   3,   6,   6,   6]
      - [  1,   1,   2,   2,   4,   6,   7,   7]
      - [  1,   2,   2,   3,   5,  10,   9,   7]
      - [  2,   2,   4,   6,   7,  12,  12,  10]
      - [  2,   4,   6,   6,   9,  12,  14,  12]
      - [  5,   6,   8,  10,  12,  15,  15,  13]
      - [  7,  10,  11,  12,  14,  13,  13,  14]
  - name: DRV_S010_FLAT
    source: derived
    description: >-
      NOT a JAXA table: stand-in, Annex K luminance IJG-scaled at 10% then tilted by 1 - 0.6*((u+v)/14 - 0.5) (flatter: high frequencies quantized more gently, low ones harder).
    values:
      - [  3,   1,   1,   2,   2,   4,   5,   6]
      - [  1,   1,   1,   2,   3,   6,   6,   6]
      - [  1,   1,   2,   2,   4,   6,   7,   5]
      - [  1,   2,   2,   3,   5,   9,   7,   5]
      - [  2,   2,   4,   6,   7,  10,   9,   7]
      - [  2,   4,   6,   6,   7,   9,   9,   7]
      - [  5,   6,   8,   8,   9,  10,   9,   7]
      - [  7,   9,   9,   9,   9,   8,   7,   7]
  - name: DRV_S020_STEEP
    source: derived
    description: >-
      NOT a JAXA table: stand-in, Annex K luminance IJG-scaled at 20% then tilted by 1 + 0.8*((u+v)/14 - 0.5) (high frequencies quantized harder, low ones softer).
    values:
      - [  2,   1,   1,   2,   4,   7,   9,  12]
      - [  1,   1,   2,   3,   4,  11,  12,  12]
      - [  2,   2,   2,   4,   8,  11,  15,  12]
      - [  2,   2,   4,   6,  10,  18,  18,  14]
      - [  3,   4,   7,  11,  15,  25,  25,  18]
      - [  4,   7,  11,  14,  18,  25,  28,  23]
      - [  9,  13,  17,  19,  25,  29,  31,  27]
      - [ 14,  19,  21,  23,  27,  26,  28,  28]
  - name: DRV_S020_FLAT
    source: derived
    description: >-
      NOT a JAXA table: stand-in, Annex K luminance IJG-scaled at 20% then tilted by 1 - 0.6*((u+v)/14 - 0.5) (flatter: high frequencies quantized more gently, low ones harder).
    values:
      - [  4,   3,   2,   4,   6,   9,  10,  12]
      - [  3,   2,   4,   5,   5,  13,  12,  11]
      - [  4,   4,   3,   5,   8,  11,  13,  10]
      - [  4,   3,   4,   6,  10,  16,  15,  10]
      - [  5,   4,   7,  11,  13,  20,  18,  12]
      - [  5,   7,  11,  12,  15,  18,  19,  14]
      - [ 10,  13,  15,  16,  18,  20,  19,  15]
      - [ 14,  17,  17,  17,  18,  16,  16,  14]
  - name: DRV_S040_STEEP
    source: derived
    description: >-
      NOT a JAXA table: stand-in, Annex K luminance IJG-scaled at 40% then tilted by 1 + 0.8*((u+v)/14 - 0.5) (high frequencies quantized harder, low ones softer).
    values:
      - [  4,   3,   3,   5,   8,  14,  19,  24]
      - [  3,   4,   5,   7,   9,  22,  24,  23]
      - [  4,   4,   5,   9,  15,  23,  30,  25]
      - [  5,   6,   8,  11,  20,  37,  36,  29]
      - [  6,   8,  14,  22,  29,  49,  48,  38]
      - [  9,  13,  22,  27,  36,  49,  55,  48]
      - [ 19,  26,  33,  39,  48,  59,  62,  54]
      - [ 29,  39,  42,  46,  55,  51,  55,  56]
  - name: DRV_S040_FLAT
    source: derived
    description: >-
      NOT a JAXA table: stand-in, Annex K luminance IJG-scaled at 40% then tilted by 1 - 0.6*((u+v)/14 - 0.5) (flatter: high frequencies quantized more gently, low ones harder).
    values:
      - [  8,   5,   5,   7,  11,  17,  21,  24]
      - [  6,   6,   7,   9,  11,  24,  24,  21]
      - [  7,   6,   7,  11,  17,  23,  27,  20]
      - [  7,   8,  10,  13,  20,  34,  29,  22]
      - [  8,  10,  16,  22,  26,  40,  36,  26]
      - [ 11,  15,  22,  25,  29,  37,  37,  29]
      - [ 21,  26,  30,  32,  36,  40,  38,  30]
      - [ 29,  35,  35,  34,  37,  31,  30,  28]
  - name: DRV_S080_STEEP
    source: derived
    description: >-
      NOT a JAXA table: stand-in, Annex K luminance IJG-scaled at 80% then tilted by 1 + 0.8*((u+v)/14 - 0.5) (high frequencies quantized harder, low ones softer).
    values:
      - [  8,   6,   6,  10,  16,  28,  39,  49]
      - [  7,   7,   8,  12,  19,  43,  48,  47]
      - [  8,   8,  11,  17,  30,  46,  58,  50]
      - [  8,  12,  16,  22,  41,  74,  71,  59]
      - [ 12,  16,  28,  45,  57,  97,  96,  76]
      - [ 17,  26,  44,  54,  72,  97, 111,  95]
      - [ 37,  51,  66,  78,  96, 119, 123, 109]
      - [ 58,  78,  85,  91, 111, 103, 110, 111]
  - name: DRV_S080_FLAT
    source: derived
    description: >-
      NOT a JAXA table: stand-in, Annex K luminance IJG-scaled at 80% then tilted by 1 - 0.6*((u+v)/14 - 0.5) (flatter: high frequencies quantized more gently, low ones harder).
    values:
      - [ 17,  11,  10,  15,  21,  35,  43,  49]
      - [ 13,  12,  13,  17,  23,  48,  48,  42]
      - [ 13,  12,  15,  21,  33,  46,  53,  41]
      - [ 13,  16,  20,  24,  41,  67,  59,  44]
      - [ 16,  20,  31,  45,  52,  80,  71,  51]
      - [ 21,  29,  44,  49,  59,  72,  75,  58]
      - [ 41,  51,  59,  64,  71,  80,  75,  60]
      - [ 58,  71,  69,  68,  75,  63,  61,  55]

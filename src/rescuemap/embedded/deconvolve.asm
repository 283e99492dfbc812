; ===========================================================================================================
; rescuemap embedded deconvolution, appended to kernel.asm (the host assembles the two together when the kernel
; deconvolves: KernelConfig.deconvolve): it uses the kernel's transform, cone, line and store, and its names.
; Entry points: dv_init (once, after store_init), sonar_push, sonar_deconvolve (below).
; ===========================================================================================================
; THE DECONVOLUTION (the desktop's rescuemap.mapping.deconvolve, with its first-order plane: refine 0).
; A raster's sonar stops go into a ring buffer (sonar_push: the sensor origin and axis as the transform gives them,
; the reading in voxel units, its status); a stop without an echo is fused as its cone there and then. The host
; then names a buffered stop whose neighbours are all in the buffer (dv_tgt: with a serpentine raster of W stops a
; row and neighbours within 2.5 steps, 2 W + 2 stops behind the newest, so RSIZE >= 4 W + 5) and calls
; sonar_deconvolve: the stop's neighbours (axes within the radius, origins within the tolerance: every entry of
; the buffer is tested), the least-squares gradient of the range over the consistent ones in the tangent plane of
; the axis (the sphere's log map; angles in half angles, so that their squares keep their precision in Q16.16),
; the incidence, touch direction, normal and distance of the plane; then the virtual rays: the cone's
; sub-directions on rings (1 + 3 n (n + 1) of them, n = min(ceil(beta A / voxel), RCAP)) whose plane range lies in
; the echo band and short of the max range, less those a neighbour's Region II holds, each fused as a line
; reading (rd_band, line_build) with the error max(ESCALE E(D), GRAZE / max(cos, CMIN)) voxels.
; Memory: 8 words a buffered stop (origin 3, axis 3, reading, status), 2 a neighbour (NBMAX), 5 a logged ray
; (RLOG: direction, range, error, for the host's cross-check).
.const RSIZE 512            ; ring buffer entries (a power of two); RMASK = RSIZE - 1
.const RMASK 511
.const NBMAX 32             ; neighbours kept at most (the desktop's max_neighbours; the first in buffer order)
.const COSRAD 0.994q        ; cos of the neighbours' radius (radius_half_angles beta)
.const OTOL 2.5q            ; their origins within this of the stop's (voxel units)
.const TANMI 2.747q         ; tan(max_incidence): the range change a consistent neighbour may show
.const SPRMIN 0.0977q       ; (radius_half_angles / 8)^2: the least spread of the offsets (half angles^2)
.const BETA 0.0436q         ; beta (rad)
.const TWOPI 6.2832q
.const RCAP 11              ; rings at most (1 + 3 RCAP (RCAP + 1) <= max_rays)
.const EBAND 1.366q         ; the echo band beyond E(A): half a voxel (a cone's centres) and a half diagonal
.const CMARG 0.5q           ; a neighbour carves to its echo less its error and this (voxels)
.const ESCALE 0.5q          ; a ray's Region I: max(ESCALE E(D), GRAZE / max(cos, CMIN)) voxels
.const GRAZE 1q
.const CMIN 0.2q
.const RLOG 400             ; rays logged a stop at most (RLOGW = 5 RLOG words)
.const RLOGW 2000
.const NBIG -2147483647
.space dv_ox RSIZE
.space dv_oy RSIZE
.space dv_oz RSIZE
.space dv_ux RSIZE
.space dv_uy RSIZE
.space dv_uz RSIZE
.space dv_r RSIZE
.space dv_st RSIZE
.space dv_nb NBMAX
.space dv_nr NBMAX
.space dv_log RLOGW
.var dv_head dv_tgt dv_fit dv_cnt dv_nbn dv_nlog dv_nring dv_psi dv_d dv_gn
.var dvOXB dvOYB dvOZB dvUXB dvUYB dvUZB dvRB dvSTB dvNBB dvNRB dvLOGB dvst
.var dvkx dvky dvkz dvux dvuy dvuz dvkr dvkst dvkE dvband
.var dve1x dve1y dve1z dve2x dve2y dve2z dvbx dvby dvbz dvcx dvcy dvcz dvax dvay dvaz
.var dvj dvjx dvjy dvjz dvjux dvjuy dvjuz dvjr dvjst dvjE dvjre dvc dvp1 dvp2 dvsn dvang dvd1 dvd2 dvdr dvdn dvre
.var dvS1 dvS2 dvS11 dvS12 dvS22 dvB1 dvB2 dvmq dvm1 dvm2 dva dvb dvcc dvlmin dvkq dvG1 dvG2
.var dvt0x dvt0y dvt0z dvtgx dvtgy dvtgz dvtcx dvtcy dvtcz dvnx dvny dvnz dvs0x dvs0y dvs0z dvcp dvsp
.var dvri dvrk dvnk dvodd dval dvca dvsa dvazi dvcaz dvsaz dvw1 dvw2 dvvx dvvy dvvz dvcn dvdist dvhx dvhy dvhz
.var dvni dvcarv dvq1 dvq2 dvq3 dvdq dvqa

dv_init:                    ; once, after store_init: the buffer's addresses (its words start at 0: no stop)
    ma dv_ox dvOXB
    ma dv_oy dvOYB
    ma dv_oz dvOZB
    ma dv_ux dvUXB
    ma dv_uy dvUYB
    ma dv_uz dvUZB
    ma dv_r dvRB
    ma dv_st dvSTB
    ma dv_nb dvNBB
    ma dv_nr dvNRB
    ma dv_log dvLOGB
    mov dv_head 0
    ret

; sonar_push: the stop into the ring buffer at dv_head; a stop without an echo (a no-return) is fused as its cone.
sonar_push:
    mov mx SONAR_MX
    mov mz SONAR_MZ
    call xf_transform
    mov A sonar
    call rd_common
    ifl2 A RV dv_echo dv_noecho
    add dvOXB dv_head t
    vm sx t
    add dvOYB dv_head t
    vm sy t
    add dvOZB dv_head t
    vm sz t
    add dvUXB dv_head t
    vm dx t
    add dvUYB dv_head t
    vm dy t
    add dvUZB dv_head t
    vm dz t
    add dvRB dv_head t
    vm A t
    add dvSTB dv_head t
    vm dvst t
    add dv_head 1 dv_head
    and dv_head RMASK dv_head
    ife dvst 2 dv_cone
    ret

dv_echo:
    mov dvst 1
    ret

dv_noecho:
    mov dvst 2
    ret

dv_cone:                    ; the cone of a stop without an echo (sonar_reading, the transform done)
    mov A sonar
    call rd_cone
    mov ccol KHEAD
    call cone_build
    ret

; sonar_deconvolve: the buffered stop dv_tgt, if an echo: its plane and its virtual rays.
sonar_deconvolve:
    and dv_tgt RMASK dv_tgt
    add dvSTB dv_tgt t
    mv t dvkst
    mov dv_nlog 0
    mov dv_fit 0
    mov dv_cnt 0
    mov dv_nbn 0
    ifner dvkst 1
    add dvOXB dv_tgt t
    mv t dvkx
    add dvOYB dv_tgt t
    mv t dvky
    add dvOZB dv_tgt t
    mv t dvkz
    add dvUXB dv_tgt t
    mv t dvux
    add dvUYB dv_tgt t
    mv t dvuy
    add dvUZB dv_tgt t
    mv t dvuz
    add dvRB dv_tgt t
    mv t dvkr
    mov PFMAX ONE           ; rd_common's, for the rays' lines
    mov SHV SSH
    mulq RMAX INVRES RV
    mulq dvkr EMAX t1       ; E(A), voxel units
    divq t1 RMAX dvkE
    call dv_basis
    call dv_scan
    call dv_plane
    call dv_rays
    ret

; dv_basis: e1, e2 with (u, e1, e2) right-handed: e1 = u x (the world axis least aligned with u), normalised.
dv_basis:
    abs dvux dvax
    abs dvuy dvay
    abs dvuz dvaz
    min dvay dvaz t1
    ifle2 dvax t1 dv_hx dv_hyz
    hyp dve1x dve1y t1
    hyp t1 dve1z t1
    divq dve1x t1 dve1x
    divq dve1y t1 dve1y
    divq dve1z t1 dve1z
    mov dvbx dve1x
    mov dvby dve1y
    mov dvbz dve1z
    call dv_cross
    mov dve2x dvcx
    mov dve2y dvcy
    mov dve2z dvcz
    ret

dv_hyz:
    ifle2 dvay dvaz dv_hy dv_hz
    ret

dv_hx:                      ; u x e_x
    mov dve1x 0
    mov dve1y dvuz
    neg dvuy dve1z
    ret

dv_hy:                      ; u x e_y
    neg dvuz dve1x
    mov dve1y 0
    mov dve1z dvux
    ret

dv_hz:                      ; u x e_z
    mov dve1x dvuy
    neg dvux dve1y
    mov dve1z 0
    ret

dv_cross:                   ; (dvcx, dvcy, dvcz) = u x (dvbx, dvby, dvbz)
    mulq dvuy dvbz t1
    mulq dvuz dvby t2
    sub t1 t2 dvcx
    mulq dvuz dvbx t1
    mulq dvux dvbz t2
    sub t1 t2 dvcy
    mulq dvux dvby t1
    mulq dvuy dvbx t2
    sub t1 t2 dvcz
    ret

; dv_scan: every buffered stop but the target: a neighbour if its axis is within the radius and its origin within
; the tolerance (the first NBMAX, with what each carves to); an echo among them enters the fit if consistent.
dv_scan:
    mov dvS1 0
    mov dvS2 0
    mov dvS11 0
    mov dvS12 0
    mov dvS22 0
    mov dvB1 0
    mov dvB2 0
    mov dvj 0
    wl dvj RSIZE dv_scan_one
    ret

dv_scan_one:
    call dv_candidate
    add dvj 1 dvj
    ret

dv_candidate:
    ifer dvj dv_tgt
    add dvUXB dvj t
    mv t dvjux
    add dvUYB dvj t
    mv t dvjuy
    add dvUZB dvj t
    mv t dvjuz
    mulq dvjux dvux dvc     ; cos of the angle between the axes
    mulq dvjuy dvuy t1
    add dvc t1 dvc
    mulq dvjuz dvuz t1
    add dvc t1 dvc
    iflr dvc COSRAD
    add dvOXB dvj t
    mv t dvjx
    add dvOYB dvj t
    mv t dvjy
    add dvOZB dvj t
    mv t dvjz
    sub dvjx dvkx t1
    sub dvjy dvky t2
    sub dvjz dvkz t3
    hyp t1 t2 t1
    hyp t1 t3 t1
    ifgr t1 OTOL
    ifger dv_nbn NBMAX
    add dvRB dvj t
    mv t dvjr
    add dvSTB dvj t
    mv t dvjst
    mov dvjre NBIG          ; carves nothing, unless an echo (to r - E - CMARG) or a no-return (to R - CMARG)
    ife dvjst 1 dv_reach_echo
    ife dvjst 2 dv_reach_none
    add dvNBB dv_nbn t
    vm dvj t
    add dvNRB dv_nbn t
    vm dvjre t
    add dv_nbn 1 dv_nbn
    ife dvjst 1 dv_fit_one
    ret

dv_reach_echo:
    mulq dvjr EMAX t1
    divq t1 RMAX dvjE
    sub dvjr dvjE dvjre
    sub dvjre CMARG dvjre
    ret

dv_reach_none:
    sub RV CMARG dvjre
    ret

; dv_fit_one: the neighbour's offset (d1, d2) = (uj . e1, uj . e2) angle / sin(angle), in half angles (the log
; map); it enters the sums if |r_j - r_k| <= max(r_j, r_k) tan(max_incidence) |delta| + E_j + E_k.
dv_fit_one:
    mulq dvjux dve1x dvp1
    mulq dvjuy dve1y t1
    add dvp1 t1 dvp1
    mulq dvjuz dve1z t1
    add dvp1 t1 dvp1
    mulq dvjux dve2x dvp2
    mulq dvjuy dve2y t1
    add dvp2 t1 dvp2
    mulq dvjuz dve2z t1
    add dvp2 t1 dvp2
    hyp dvp1 dvp2 dvsn
    atan2 dvsn dvc dvang
    mov dvd1 0
    mov dvd2 0
    ifg dvsn 0 dv_logmap
    sub dvjr dvkr dvdr
    hyp dvd1 dvd2 dvdn
    max dvjr dvkr t1
    mulq t1 TANMI t1
    mulq dvdn BETA t2
    mulq t1 t2 dvre
    add dvre dvjE dvre
    add dvre dvkE dvre
    abs dvdr t1
    ifgr t1 dvre
    add dv_cnt 1 dv_cnt
    add dvS1 dvd1 dvS1
    add dvS2 dvd2 dvS2
    mulq dvd1 dvd1 t1
    add dvS11 t1 dvS11
    mulq dvd1 dvd2 t1
    add dvS12 t1 dvS12
    mulq dvd2 dvd2 t1
    add dvS22 t1 dvS22
    mulq dvd1 dvdr t1
    add dvB1 t1 dvB1
    mulq dvd2 dvdr t1
    add dvB2 t1 dvB2
    ret

dv_logmap:
    divq dvang dvsn t1
    mulq t1 INVB t1
    mulq dvp1 t1 dvd1
    mulq dvp2 t1 dvd2
    ret

; dv_plane: fitted when at least 3 neighbours entered and the offsets' covariance has its least eigenvalue at
; least SPRMIN; then G from the normal equations (G = 0 otherwise: the plane facing the axis). psi = atan(|G| / r),
; t0 the unit gradient, touch w = cos(b) u - sin(b) t0, tangent sin(b) u + cos(b) t0, normal cos(psi) w -
; sin(psi) tangent, distance r cos(psi) (G in voxels a half angle: |G| / r in 1/rad is |G| / (beta r)).
dv_plane:
    ifge dv_cnt 3 dv_spread
    mov dvG1 0
    mov dvG2 0
    ift dv_fit dv_solve
    hyp dvG1 dvG2 dv_gn
    ife2 dv_gn 0 dv_flat dv_tilted
    ret

dv_spread:
    shl dv_cnt 16 dvmq
    divq dvS1 dvmq dvm1
    divq dvS2 dvmq dvm2
    divq dvS11 dvmq dva
    mulq dvm1 dvm1 t1
    sub dva t1 dva
    divq dvS12 dvmq dvb
    mulq dvm1 dvm2 t1
    sub dvb t1 dvb
    divq dvS22 dvmq dvcc
    mulq dvm2 dvm2 t1
    sub dvcc t1 dvcc
    add dva dvcc t1
    shr t1 1 t1
    sub dva dvcc t2
    shr t2 1 t2
    hyp t2 dvb t3
    sub t1 t3 dvlmin
    ifge dvlmin SPRMIN dv_fitted
    ret

dv_fitted:
    mov dv_fit 1
    ret

dv_solve:                   ; [S11 S12; S12 S22] G = B by one elimination (S22 > 0 and the pivot > 0: the spread)
    divq dvS12 dvS22 dvkq
    mulq dvkq dvB2 t1
    sub dvB1 t1 t1
    mulq dvkq dvS12 t2
    sub dvS11 t2 t2
    divq t1 t2 dvG1
    mulq dvS12 dvG1 t1
    sub dvB2 t1 t1
    divq t1 dvS22 dvG2
    ret

dv_flat:                    ; G = 0: the plane facing the axis
    mov dvt0x dve1x
    mov dvt0y dve1y
    mov dvt0z dve1z
    mov dv_psi 0
    mov dvnx dvux
    mov dvny dvuy
    mov dvnz dvuz
    mov dv_d dvkr
    ret

dv_tilted:
    divq dvG1 dv_gn t1
    divq dvG2 dv_gn t2
    mulq t1 dve1x dvt0x
    mulq t2 dve2x t3
    add dvt0x t3 dvt0x
    mulq t1 dve1y dvt0y
    mulq t2 dve2y t3
    add dvt0y t3 dvt0y
    mulq t1 dve1z dvt0z
    mulq t2 dve2z t3
    add dvt0z t3 dvt0z
    mulq dvkr BETA t1
    atan2 dv_gn t1 dv_psi
    cos dv_psi dvcp
    sin dv_psi dvsp
    mulq COSB dvux t1       ; touch and tangent, then the normal, x
    mulq SINB dvt0x t2
    sub t1 t2 dvtcx
    mulq SINB dvux t1
    mulq COSB dvt0x t2
    add t1 t2 dvtgx
    mulq dvcp dvtcx t1
    mulq dvsp dvtgx t2
    sub t1 t2 dvnx
    mulq COSB dvuy t1       ; y
    mulq SINB dvt0y t2
    sub t1 t2 dvtcy
    mulq SINB dvuy t1
    mulq COSB dvt0y t2
    add t1 t2 dvtgy
    mulq dvcp dvtcy t1
    mulq dvsp dvtgy t2
    sub t1 t2 dvny
    mulq COSB dvuz t1       ; z
    mulq SINB dvt0z t2
    sub t1 t2 dvtcz
    mulq SINB dvuz t1
    mulq COSB dvt0z t2
    add t1 t2 dvtgz
    mulq dvcp dvtcz t1
    mulq dvsp dvtgz t2
    sub t1 t2 dvnz
    mulq dvkr dvcp dv_d
    ret

; dv_rays: ring i of n (i = 0: the axis) at alpha = beta i / n, 6 i azimuths (k + (i mod 2) / 2) 2 pi / (6 i) from
; t0 (the gradient, the azimuth the desktop starts from), about the axis: v = cos(a) u + sin(a) (cos(az) t0 +
; sin(az) s0), s0 = u x t0.
dv_rays:
    mov dvbx dvt0x
    mov dvby dvt0y
    mov dvbz dvt0z
    call dv_cross
    mov dvs0x dvcx
    mov dvs0y dvcy
    mov dvs0z dvcz
    mulq dvkr BETA t1       ; n = min(ceil(beta A), RCAP), A in voxels
    add t1 65535 t1
    shr t1 16 dv_nring
    min dv_nring RCAP dv_nring
    add dvkE EBAND dvband
    mov dvri 0
    wle dvri dv_nring dv_ring
    ret

dv_ring:
    mov dval 0
    ifg dvri 0 dv_alpha
    cos dval dvca
    sin dval dvsa
    mul dvri 6 dvnk
    max dvnk 1 dvnk
    and dvri 1 dvodd
    mov dvrk 0
    wl dvrk dvnk dv_ray
    add dvri 1 dvri
    ret

dv_alpha:
    shl dvri 16 t1
    shl dv_nring 16 t2
    divq t1 t2 t1
    mulq t1 BETA dval
    ret

dv_ray:
    call dv_ray_one
    add dvrk 1 dvrk
    ret

dv_ray_one:
    shl dvrk 1 t1           ; azimuth (2 k + odd) / (2 n_k) turns
    add t1 dvodd t1
    shl t1 16 t1
    shl dvnk 17 t2
    divq t1 t2 t1
    mulq t1 TWOPI dvazi
    cos dvazi dvcaz
    sin dvazi dvsaz
    mulq dvsa dvcaz dvw1
    mulq dvsa dvsaz dvw2
    mulq dvca dvux dvvx
    mulq dvw1 dvt0x t1
    add dvvx t1 dvvx
    mulq dvw2 dvs0x t1
    add dvvx t1 dvvx
    mulq dvca dvuy dvvy
    mulq dvw1 dvt0y t1
    add dvvy t1 dvvy
    mulq dvw2 dvs0y t1
    add dvvy t1 dvvy
    mulq dvca dvuz dvvz
    mulq dvw1 dvt0z t1
    add dvvz t1 dvvz
    mulq dvw2 dvs0z t1
    add dvvz t1 dvvz
    hyp dvvx dvvy t1        ; |v| = 1 to the last bit, as the transform's axis
    hyp t1 dvvz t1
    divq dvvx t1 dvvx
    divq dvvy t1 dvvy
    divq dvvz t1 dvvz
    mulq dvvx dvnx dvcn     ; cos of the incidence on the plane
    mulq dvvy dvny t1
    add dvcn t1 dvcn
    mulq dvvz dvnz t1
    add dvcn t1 dvcn
    ifler dvcn 0
    divq dv_d dvcn dvdist   ; the plane's range along v, at least the reading
    max dvdist dvkr dvdist
    sub dvdist dvkr t1
    ifgr t1 dvband
    ifger dvdist RV
    mulq dvdist dvvx t1     ; the hit point
    add dvkx t1 dvhx
    mulq dvdist dvvy t1
    add dvky t1 dvhy
    mulq dvdist dvvz t1
    add dvkz t1 dvhz
    mov dvcarv 0
    mov dvni 0
    wl dvni dv_nbn dv_carve
    iftr dvcarv
    call dv_emit
    ret

dv_carve:
    call dv_carve_one
    add dvni 1 dvni
    ret

dv_carve_one:               ; carved: inside neighbour j's cone and nearer than what it carves to
    add dvNRB dvni t
    mv t dvjre
    ifler dvjre 0
    add dvNBB dvni t
    mv t dvj
    add dvOXB dvj t
    mv t dvjx
    add dvOYB dvj t
    mv t dvjy
    add dvOZB dvj t
    mv t dvjz
    sub dvhx dvjx dvq1
    sub dvhy dvjy dvq2
    sub dvhz dvjz dvq3
    hyp dvq1 dvq2 t1
    hyp t1 dvq3 dvdq
    ifger dvdq dvjre
    add dvUXB dvj t
    mv t dvjux
    add dvUYB dvj t
    mv t dvjuy
    add dvUZB dvj t
    mv t dvjuz
    mulq dvq1 dvjux dvqa
    mulq dvq2 dvjuy t1
    add dvqa t1 dvqa
    mulq dvq3 dvjuz t1
    add dvqa t1 dvqa
    mulq dvdq COSB t1
    iflr dvqa t1
    mov dvcarv 1
    mov dvni dv_nbn
    ret

; dv_emit: the ray as a line reading from the stop's origin: A = its range, E = max(ESCALE E(D), GRAZE /
; max(cos, CMIN)); logged (direction, range, error) for the host.
dv_emit:
    mulq dvdist EMAX t1
    divq t1 RMAX t1
    mulq t1 ESCALE t1
    max dvcn CMIN t2
    divq GRAZE t2 t2
    max t1 t2 E
    ifl dv_nlog RLOG dv_log_ray
    mov sx dvkx
    mov sy dvky
    mov sz dvkz
    mov dx dvvx
    mov dy dvvy
    mov dz dvvz
    mov A dvdist
    call rd_band
    mov ccol KHEAD
    call line_build
    ret

dv_log_ray:
    mul dv_nlog 5 t1
    add dvLOGB t1 t
    vm dvvx t
    add t 1 t
    vm dvvy t
    add t 1 t
    vm dvvz t
    add t 1 t
    vm dvdist t
    add t 1 t
    vm E t
    add dv_nlog 1 dv_nlog
    ret
